"""``python -m deepirl.cli``: the ``deepirl`` command."""

import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
