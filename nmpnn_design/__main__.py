"""``python -m nmpnn_design``: the ``nmpnn-design`` command (:func:`nmpnn_design.cli.main`)."""

import sys

from .cli import main

__all__ = []

if __name__ == "__main__":
    sys.exit(main())
