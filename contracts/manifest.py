"""The clip manifest: the contract between the renderer (training/clips.py) and its
readers (study/, app/, the bots), docs/architecture.md "Contracts".

One file, `<set>/manifest.json` (`MANIFEST_FILE`), per clip set. `Manifest` is the only
writer and reader: `Manifest.read(folder)` validates a file and says clearly what is wrong
with an old (unversioned) or foreign one; `manifest.write(folder)` writes it atomically.
Coordinates: pixels are continuous, origin at the image's top-left corner, x right, y down;
`t` is video time (s); the motion starts at `motion_start_s` and lasts `duration_s`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from contracts.resources import write_private

MANIFEST_FILE = "manifest.json"
#: Bumped whenever a field changes meaning; readers refuse other versions.
MANIFEST_VERSION = 2

Vec3 = tuple[float, float, float]
Px = tuple[float, float]


class ManifestError(ValueError):
    """A manifest is missing or does not follow the contract."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Frame(_Strict):
    t: float  # video seconds
    ee_world: Vec3
    ee_px: Px
    path_length: float  # cumulative, metres


class Clip(_Strict):
    id: str
    file: str
    method: str
    category: str
    scenario_seed: int
    scenario_index: int
    true_goal: int = Field(ge=0)
    goals_world: list[Vec3]
    goals_px: list[Px]
    motion_start_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)
    n_frames: int = Field(ge=1)
    path_length_total: float = Field(ge=0)
    frames: list[Frame] = Field(min_length=2)


class Camera(_Strict):
    position: Vec3
    look_at: Vec3
    fovy_deg: float
    intrinsics: dict[str, float]


class ClipSet(_Strict):
    name: str
    created: str  # ISO 8601, UTC
    fps: int = Field(gt=0)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    camera: Camera
    env_config_hash: str
    hold_start_s: float
    hold_end_s: float
    #: The scenario seed. Secret for a real study: it regenerates every scenario's goals.
    seed: int
    per_category: int
    methods: list[str]


class Skipped(_Strict):
    method: str
    category: str
    scenario_seed: int
    scenario_index: int
    reason: str


class Manifest(_Strict):
    version: Literal[2] = 2  # MANIFEST_VERSION
    clip_set: ClipSet = Field(alias="set")
    clips: list[Clip]
    skipped: list[Skipped] = []

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @classmethod
    def path(cls, folder: str | Path) -> Path:
        return Path(folder) / MANIFEST_FILE

    @classmethod
    def read(cls, source: str | Path) -> Manifest:
        """The manifest of a clip-set folder (or of the manifest file itself)."""
        path = Path(source)
        if path.is_dir():
            path = cls.path(path)
        if not path.is_file():
            raise ManifestError(f"no {MANIFEST_FILE} at {path}: render the clip set with "
                                "`legible render`")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ManifestError(f"{path} is not valid JSON: {exc}") from exc
        if not isinstance(data, dict) or "clips" not in data:
            raise ManifestError(f"{path} is not a clip manifest (no 'clips')")
        version = data.get("version")
        if version != MANIFEST_VERSION:
            what = "an old manifest without a version" if version is None else \
                f"manifest version {version!r}"
            raise ManifestError(f"{path} is {what}; this Legible reads version "
                                f"{MANIFEST_VERSION}: render the set again with `legible "
                                "render` (unchanged clips are reused)")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            raise ManifestError(f"{path}: {where}: {first['msg']} "
                                f"({exc.error_count()} problem(s))") from exc

    @classmethod
    def read_if_present(cls, folder: str | Path) -> Manifest | None:
        """The folder's manifest, or None when it has none or one this version cannot read
        (a renderer resuming into it then starts afresh)."""
        try:
            return cls.read(folder)
        except ManifestError:
            return None

    def write(self, folder: str | Path) -> Path:
        """Write `<folder>/manifest.json` atomically (temporary file, then rename)."""
        return self.write_file(self.path(folder))

    def write_file(self, path: str | Path) -> Path:
        """Write the manifest to `path` atomically (a tracks-only set is one file)."""
        # readable by its owner only: it holds every clip's true goal and the seed
        return write_private(path, self.model_dump_json(by_alias=True))

    def clip_files(self, folder: str | Path) -> dict[str, Path]:
        """Clip id → its video file."""
        return {c.id: Path(folder) / c.file for c in self.clips}


def manifests_under(root: str | Path) -> list[tuple[Path, Manifest]]:
    """(folder, manifest) of a clip-set folder, a manifest file, or every clip set one
    level below a folder; a clear error when there is none."""
    root = Path(root)
    if root.is_file():
        return [(root.parent, Manifest.read(root))]
    if Manifest.path(root).is_file():
        return [(root, Manifest.read(root))]
    found = sorted(p.parent for p in root.glob(f"*/{MANIFEST_FILE}"))
    if not found:
        raise ManifestError(f"no {MANIFEST_FILE} in {root} or in its sub-folders")
    return [(folder, Manifest.read(folder)) for folder in found]
