"""``python -m exact`` runs the command line (see :mod:`exact.cli`)."""

import sys

from .cli import main

sys.exit(main())
