"""``python -m bearingrl.cli ...``: the same as the ``bearingrl`` console script."""

import sys

from bearingrl.cli import main

if __name__ == "__main__":
    sys.exit(main())
