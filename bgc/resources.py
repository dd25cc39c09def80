"""Where bgc finds the files it ships: the grammar and the model libraries.

The repository's top-level `grammar/` and `libraries/` folders are the source of truth.  A wheel carries a
copy of both inside the package (`bgc/_data/`, made by setup.py's build step), read through
importlib.resources; a source checkout or an editable install reads the top-level folders directly.
"""
from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parent.parent


@lru_cache(maxsize=None)
def data_dir(name: str) -> Path:
    """The folder `name` (`grammar` or `libraries`): packaged copy first, else the checkout's."""
    packaged = resources.files("bgc") / "_data" / name
    if packaged.is_dir():
        return Path(str(packaged))
    return _CHECKOUT / name


def grammar_path() -> Path:
    return data_dir("grammar") / "bgc.lark"


def libraries_dir() -> Path:
    return data_dir("libraries")
