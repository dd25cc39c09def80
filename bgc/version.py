"""The version of bgc, in a module of its own: the package `__init__` re-exports it, the compiler's
passes and pyproject.toml (`[tool.setuptools.dynamic]`) read it from here, so that no module below the
package entry point imports upward from `bgc/__init__.py`."""

__version__ = "0.1.0"
