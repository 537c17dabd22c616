"""Where the folders that ship with the code are: templates/, static/, migrations/ and
policies/.

In a checkout (and an editable install) they are top-level folders beside the packages, as
the layout names them; in a wheel they are package data of their owner (`app.templates`,
`app.static`, `app.migrations`, `legible.policies`, mapped in pyproject.toml), found through
importlib.resources, so a plain `pip install .` serves the study from any folder.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def shipped_folder(owner: str, name: str) -> Path:
    """The folder `name` shipped with package `owner` (installed), else the checkout's."""
    installed = Path(str(files(owner))) / name
    return installed if installed.is_dir() else _SOURCE_ROOT / name
