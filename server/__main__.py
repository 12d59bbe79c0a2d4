"""``python -m uvms.server``: run the console (see server.main)."""

import sys

from .main import main

sys.exit(main())
