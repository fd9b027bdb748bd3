"""``python -m swarmfly``: the ``swarmfly`` command line (:func:`swarmfly.cli.main`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
