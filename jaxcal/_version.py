"""jaxcal's version, written here only (pyproject.toml reads it; model files and run journals
record it)."""

__version__ = "0.1.0"
