"""Off-screen rendering of the participant's view, pixel projection, and H.264 encoding.

- `select_gl_backend` picks MuJoCo's off-screen backend before mujoco is imported: EGL
  (works on the CPU through Mesa's llvmpipe), else OSMesa, else a clear error that says
  what to install. A `MUJOCO_GL` already set is respected.
- `Camera` projects world points to pixels with the same pinhole model MuJoCo renders with
  (tested against the rendered pixels).
- `encode` writes browser-ready video: H.264 (libx264), yuv420p, constant frame rate,
  `+faststart` (the index before the data, so browsers start playing at once), through
  imageio-ffmpeg, which brings its own ffmpeg.
"""

from __future__ import annotations

import ctypes.util
import itertools
import os
import re
import subprocess
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


class RenderError(RuntimeError):
    """Off-screen rendering is not available on this machine."""


#: MuJoCo's off-screen backends, best first, with the library each needs.
_BACKENDS = {"egl": "EGL", "osmesa": "OSMesa"}
_INSTALL_HINT = ("install EGL (Debian: apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
                 "(apt-get install libosmesa6)")


def select_gl_backend() -> str:
    """Set MUJOCO_GL to a working off-screen backend; returns it.

    MuJoCo reads MUJOCO_GL when it is imported, so this must run before anything imports
    mujoco (the CLI calls it first thing in every command that renders). A MUJOCO_GL already
    set is respected when its library is there (or when it names another backend, such as
    glfw on a desktop); otherwise the error says what to install, instead of MuJoCo's own
    failure at the first frame."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        library = _BACKENDS.get(chosen.lower())
        if library and not ctypes.util.find_library(library):
            raise RenderError(f"MUJOCO_GL={chosen}, but {library} is not installed: "
                              f"{_INSTALL_HINT}, or unset MUJOCO_GL to let Legible choose")
        return chosen
    for backend, library in _BACKENDS.items():
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    raise RenderError(f"no off-screen OpenGL found: {_INSTALL_HINT}")


@dataclass(frozen=True)
class Camera:
    """A MuJoCo camera's pose and intrinsics at one image size, optionally cropped to a part
    of its frame (RenderConfig.crop): a zoom and a shifted principal point."""

    position: NDArray[np.float64]  # (3,)
    rotation: NDArray[np.float64]  # (3, 3): columns are the camera's x (right), y (up), z (back)
    fovy_deg: float  # the uncropped frame's vertical field of view
    width: int
    height: int
    crop: tuple[float, float, float, float] | None = None

    @property
    def zoom(self) -> float:
        return 1.0 if self.crop is None else 1.0 / (self.crop[2] - self.crop[0])

    @property
    def focal_px(self) -> float:
        return 0.5 * self.height / np.tan(np.deg2rad(self.fovy_deg) / 2) * self.zoom

    @property
    def principal_px(self) -> tuple[float, float]:
        """Where the optical axis meets the image: the centre, unless a crop moved it."""
        if self.crop is None:
            return 0.5 * self.width, 0.5 * self.height
        left, top, right, bottom = self.crop
        dx, dy = ((left + right) / 2 - 0.5) * self.width, ((top + bottom) / 2 - 0.5) * self.height
        return 0.5 * self.width - dx * self.zoom, 0.5 * self.height - dy * self.zoom

    def project(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """World points (..., 3) → pixel coordinates (..., 2), origin top-left, x right."""
        local = (np.asarray(points, float) - self.position) @ self.rotation
        depth = -local[..., 2]
        f, (cx, cy) = self.focal_px, self.principal_px
        u = cx + f * local[..., 0] / depth
        v = cy - f * local[..., 1] / depth
        return np.stack([u, v], axis=-1)

    def look_at(self, distance: float = 1.0) -> NDArray[np.float64]:
        return self.position - distance * self.rotation[:, 2]

    def to_json(self) -> dict:
        """The manifest's camera: its field of view as rendered (narrower when cropped)."""
        f, (cx, cy) = self.focal_px, self.principal_px
        return {"position": self.position.tolist(), "look_at": self.look_at().tolist(),
                "fovy_deg": float(np.rad2deg(2 * np.arctan(0.5 * self.height / f))),
                "intrinsics": {"fx": f, "fy": f, "cx": cx, "cy": cy}}


def camera_from(model, data, camera_id: int, width: int, height: int,
                crop: tuple[float, float, float, float] | None = None) -> Camera:
    return Camera(data.cam_xpos[camera_id].copy(), data.cam_xmat[camera_id].reshape(3, 3).copy(),
                  float(model.cam_fovy[camera_id]), width, height, crop)


#: Metres per pixel of the virtual sensor MuJoCo's intrinsic camera is given (any scale
#: works: focal length and principal point are set in the same unit).
_SENSOR_PX = 1e-3


def cropped_model(model, camera_id: int, camera: Camera):
    """A copy of `model` whose camera renders `camera`'s crop: MuJoCo's intrinsic camera
    (sensor size, focal length and principal offset), which replaces the field of view. A
    copy, because compiled models are cached and shared (training.scene.build_model)."""
    import copy

    model = copy.deepcopy(model)
    f, (cx, cy) = camera.focal_px, camera.principal_px
    s = _SENSOR_PX
    model.cam_sensorsize[camera_id] = [camera.width * s, camera.height * s]
    model.cam_resolution[camera_id] = [camera.width, camera.height]
    model.cam_intrinsic[camera_id] = [f * s, f * s, (0.5 * camera.width - cx) * s,
                                      (0.5 * camera.height - cy) * s]
    return model


def encode(frames: Iterable[NDArray[np.uint8]], path: str | Path, width: int, height: int,
           fps: int, crf: int = 20) -> int:
    """Write RGB frames as H.264/yuv420p/+faststart at a constant rate; returns the count."""
    import imageio_ffmpeg

    path = Path(path)
    writer = imageio_ffmpeg.write_frames(
        str(path), (width, height), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
        macro_block_size=2, quality=None, ffmpeg_log_level="error",
        output_params=["-crf", str(crf), "-preset", "veryfast", "-movflags", "+faststart",
                       "-fps_mode", "cfr", "-profile:v", "high"])
    writer.send(None)
    count = 0
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
        count += 1
    writer.close()
    return count


#: The file sizes clips are padded to: 64 KiB times powers of √2 (at most 41 % more bytes).
#: Every clip has a size of its own, and a size is what a player is told first, so sizes
#: would name clips (and with them their goals) to anyone who has seen a set's files:
#: `pad_alike` gives every clip of a set one of these sizes, the same for all.
BUCKET_BASE_BYTES = 1 << 16
BUCKET_RATIO = 2 ** 0.5
#: A padding box's header (size and type); a gap smaller than it cannot be filled.
BOX_HEADER_BYTES = 8


def _buckets() -> Iterator[int]:
    """The bucket sizes, smallest first, without end."""
    bucket = float(BUCKET_BASE_BYTES)
    while True:
        yield int(bucket)
        bucket *= BUCKET_RATIO


def bucket_sizes(limit: int) -> list[int]:
    """Every bucket up to `limit` bytes, smallest first."""
    return list(itertools.takewhile(lambda b: b <= limit, _buckets()))


def bucket_size(size: int) -> int:
    """The smallest bucket of at least `size` bytes."""
    return next(b for b in _buckets() if b >= size)


def pad_alike(paths: list[Path]) -> int:
    """Pad MP4 files to one size, the smallest bucket that holds each of them with room for
    a padding box: a top-level `free` box at the end (ISO/IEC 14496-12: a box players skip;
    the index before the data stays first, and no sample moves). Returns the size. Files
    padded before keep their boxes and get another where the set's size grew."""
    sizes = {path: path.stat().st_size for path in paths}
    if not sizes:
        return 0
    target = bucket_size(max(sizes.values()))
    while any(0 < target - n < BOX_HEADER_BYTES for n in sizes.values()):
        target = bucket_size(target + 1)
    for path, size in sizes.items():
        if size < target:
            gap = target - size
            with open(path, "ab") as f:
                f.write(gap.to_bytes(4, "big") + b"free" + bytes(gap - BOX_HEADER_BYTES))
    return target


@dataclass(frozen=True)
class VideoInfo:
    codec: str
    profile: str
    pix_fmt: str
    width: int
    height: int
    fps: float
    frames: int
    moov_before_mdat: bool


def _top_level_atoms(path: Path) -> list[str]:
    atoms, data = [], path.read_bytes()
    pos = 0
    while pos + 8 <= len(data):
        size = int.from_bytes(data[pos:pos + 4], "big")
        atoms.append(data[pos + 4:pos + 8].decode("latin-1"))
        if size == 1:
            size = int.from_bytes(data[pos + 8:pos + 16], "big")
        if size < 8:
            break
        pos += size
    return atoms


def probe(path: str | Path) -> VideoInfo:
    """What a browser will see: codec, profile, pixel format, size, rate, frame count."""
    import imageio_ffmpeg

    path = Path(path)
    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path),
                          "-map", "0:v:0", "-c", "copy", "-f", "null", "-"],
                         capture_output=True, text=True).stderr
    stream = re.search(r"Stream #0:0.*?: Video: (\w+)(?: \((\w[^)]*)\))?.*?, (\w+)\(?.*?, "
                       r"(\d+)x(\d+).*?, ([\d.]+) fps", out)
    frames = re.findall(r"frame=\s*(\d+)", out)
    if not stream or not frames:
        raise ValueError(f"{path}: not a readable video\n{out[-500:]}")
    atoms = _top_level_atoms(path)
    return VideoInfo(codec=stream.group(1), profile=stream.group(2) or "",
                     pix_fmt=stream.group(3), width=int(stream.group(4)),
                     height=int(stream.group(5)), fps=float(stream.group(6)),
                     frames=int(frames[-1]),
                     moov_before_mdat="moov" in atoms and "mdat" in atoms
                     and atoms.index("moov") < atoms.index("mdat"))
