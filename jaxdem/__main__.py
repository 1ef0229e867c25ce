"""``python -m jaxdem``: the command line (see jaxdem.cli)."""

from jaxdem.cli import entry

entry()
