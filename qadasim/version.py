"""The package version (a leaf module, so any layer may record it in its outputs)."""
__version__ = "0.1.0"
