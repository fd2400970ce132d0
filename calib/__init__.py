"""calib: calibrate bonded-particle DEM models of crop straw being cut (LIGGGHTS + calib's parallel bond).

Importing calib changes nothing in the process (no environment variable, no library setting).
"""

__version__ = "0.1.0"
