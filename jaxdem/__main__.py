"""``python -m jaxdem``: the command line (see jaxdem.cli)."""

import sys

from .cli import main

sys.exit(main())
