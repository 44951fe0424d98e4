"""The package's version: the one source of it (pyproject.toml reads it from here), recorded
in every file the package writes."""

__version__ = "0.1.0"
