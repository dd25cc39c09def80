"""Packaging hook: the wheel carries the grammar and the model libraries (see bgc/resources.py).

Everything else about the package is declared in pyproject.toml.  The top-level `grammar/` and
`libraries/` folders stay the source of truth; the build copies them into `bgc/_data/`.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


class build_py_with_data(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return                        # an editable install reads the checkout's folders
        target = Path(self.build_lib) / "bgc" / "_data"
        for name in ("grammar", "libraries"):
            dest = target / name
            if dest.exists():
                shutil.rmtree(dest)
            shutil.copytree(HERE / name, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": build_py_with_data})
