"""The package version, stated once: ``lapgrasp.__version__`` and the wheel's (``[tool.hatch.version]``)."""

__version__ = "0.1.0"
