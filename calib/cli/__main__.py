"""``python -m calib.cli``: the same command line as ``calib``."""
from . import main

main()
