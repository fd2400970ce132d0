"""calib: calibrate bonded-particle DEM models of crop straw being cut (LIGGGHTS + calib's parallel bond)."""
__version__ = "0.1.0"
