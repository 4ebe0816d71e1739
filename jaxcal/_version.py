"""jaxcal's version (also in pyproject.toml; model files and run journals record it)."""

__version__ = "0.1.0"
