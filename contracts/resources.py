"""Where the folders that ship with the code are: templates/, static/, migrations/ and
policies/.

In a checkout (and an editable install) they are top-level folders beside the packages, as
the layout names them; in a wheel they are package data of their owner (`app.templates`,
`app.static`, `app.migrations`, `legible.policies`, mapped in pyproject.toml), found through
importlib.resources, so a plain `pip install .` serves the study from any folder. Also the
one way to write a file only its owner may read (`write_private`).
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def shipped_folder(owner: str, name: str) -> Path:
    """The folder `name` shipped with package `owner` (installed), else the checkout's."""
    installed = Path(str(files(owner))) / name
    return installed if installed.is_dir() else _SOURCE_ROOT / name


def write_private(path: str | Path, text: str) -> Path:
    """Write `text` to `path` atomically (a temporary file, then a rename), readable by its
    owner only (0600): clip manifests and a render's pending seed hold what regenerates
    every true goal."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)  # also when an older .tmp with looser bits was there
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)
    return path
