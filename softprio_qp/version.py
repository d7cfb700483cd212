"""The package version (one place, read by the records and the CLI)."""

__version__ = "0.1.0"
