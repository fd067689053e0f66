"""The package's version, in one place (the facade re-exports it as ``chmpc.__version__``)."""

__version__ = "0.1.0"
