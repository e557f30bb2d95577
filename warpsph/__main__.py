"""``python -m warpsph ...``: the same command line as ``warpsph``."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
