"""The version of jaxdem: its one source (``pyproject.toml`` reads it from here)."""

__version__ = "0.6.0"
