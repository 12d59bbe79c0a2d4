"""uvms: robust prescribed-performance force/position control of underwater vehicle-manipulator systems.

This package is the composition root: the ``uvms`` command line, the scenario loader that splits one
TOML file into plant (``uvms.sim``) and controller (``uvms.controller``) settings, and the offline
closed loop. It may import every other package; none of them imports it.
"""

__version__ = "0.1.0"
