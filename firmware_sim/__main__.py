"""``python -m stringfold.firmware_sim --servos 1,2,3 ...``: the same as ``stringfold sim-bus ...``."""
import sys

from .commands import main

if __name__ == "__main__":
    sys.exit(main())
