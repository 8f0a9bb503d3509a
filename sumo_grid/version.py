"""The one place the version is written (pyproject.toml reads it from here; the package
and the provenance stamp import it)."""

__version__ = "0.1.0"
