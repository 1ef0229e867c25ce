"""``python -m jaxdem``: the command line (see jaxdem.cli)."""

import sys

from jaxdem.cli import main

sys.exit(main())
