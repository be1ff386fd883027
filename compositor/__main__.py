"""``python -m compositor`` is the ``rainify`` command."""

import sys

from .cli import main

# Guarded: spawned worker processes (farm backends) import the parent's __main__ module.
if __name__ == "__main__":
    sys.exit(main())
