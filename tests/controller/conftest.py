import sys
from pathlib import Path

# the helpers module lives next to the tests (tests/ has no packages)
sys.path.insert(0, str(Path(__file__).parent))
