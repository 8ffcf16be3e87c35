"""The package version (a leaf: the command line reads it without the package face)."""

__version__ = "0.1.0"
