"""Where each frame of an MP4 lies in the file and when it plays: what paces a video.

A clip's last frames show the tool at the true goal, so the server must not hand out a byte
of a frame before playback gets near it. A fixed head plus a share of the file proportional
to the time played is not enough: H.264 frames differ in size, and libx264 writes B-frames,
so the file holds some frames before others that play earlier. This module reads the
index (`moov`, first in the file with `+faststart`) and gives, per sample in file order,
its byte range and its presentation time (decode time from `stts` plus the composition
offset from `ctts`, less the edit list's start), so that `app.services.streaming` can serve
exactly the bytes of the frames that play by a given moment.

Only what the clips need is read: the first video track, 32- or 64-bit chunk offsets.
Anything else (no index, a fragmented file) gives None, and the proportional rule applies.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Timeline:
    #: Per sample, in file order: first byte, byte past its end, presentation time (s).
    starts: NDArray[np.int64]
    ends: NDArray[np.int64]
    pts: NDArray[np.float64]
    size: int

    @property
    def head(self) -> int:
        """The index and the first frame: what a player needs before it can show anything."""
        return int(self.ends[0])

    @property
    def played_by(self) -> NDArray[np.float64]:
        """Per sample, the latest presentation time among it and every sample before it in
        the file: a prefix ending after sample k is safe once playback reaches this."""
        return np.maximum.accumulate(self.pts)


def _boxes(data: bytes, start: int, end: int):
    """(type, payload start, box end) of the boxes in data[start:end]."""
    pos = start
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        header = 8
        if size == 1:
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
            header = 16
        elif size == 0:
            size = end - pos
        if size < header or pos + size > end:
            return
        yield kind.decode("latin-1"), pos + header, pos + size
        pos += size


def _child(data: bytes, start: int, end: int, kind: str) -> tuple[int, int] | None:
    for k, s, e in _boxes(data, start, end):
        if k == kind:
            return s, e
    return None


def _path(data: bytes, start: int, end: int, *kinds: str) -> tuple[int, int] | None:
    span: tuple[int, int] | None = (start, end)
    for kind in kinds:
        if span is None:
            return None
        span = _child(data, span[0], span[1], kind)
    return span


def _table(data: bytes, span: tuple[int, int], entry: str, skip: int = 0) -> list[tuple]:
    """A full box's entries (after version/flags, `skip` more bytes, the entry count)."""
    s = span[0] + 4 + skip
    (count,) = struct.unpack(">I", data[s:s + 4])
    width = struct.calcsize(">" + entry)
    return [struct.unpack(">" + entry, data[s + 4 + i * width:s + 4 + (i + 1) * width])
            for i in range(count)]


def parse(data: bytes, size: int) -> Timeline | None:
    """The timeline of an MP4 whose first bytes (holding the whole `moov`) are `data`."""
    moov = _child(data, 0, len(data), "moov")
    if moov is None:
        return None
    for kind, s, e in _boxes(data, *moov):
        if kind != "trak":
            continue
        hdlr = _path(data, s, e, "mdia", "hdlr")
        if hdlr is None or data[hdlr[0] + 8:hdlr[0] + 12] != b"vide":
            continue
        mdhd = _path(data, s, e, "mdia", "mdhd")
        stbl = _path(data, s, e, "mdia", "minf", "stbl")
        if mdhd is None or stbl is None:
            return None
        version = data[mdhd[0]]
        timescale = struct.unpack(">I", data[mdhd[0] + (20 if version == 1 else 12):][:4])[0]
        return _timeline(data, stbl, s, e, timescale, size)
    return None


def _timeline(data: bytes, stbl: tuple[int, int], trak_s: int, trak_e: int, timescale: int,
              size: int) -> Timeline | None:
    stsz = _child(data, *stbl, "stsz")
    stsc = _child(data, *stbl, "stsc")
    stts = _child(data, *stbl, "stts")
    chunks = _child(data, *stbl, "stco") or _child(data, *stbl, "co64")
    if not (stsz and stsc and stts and chunks):
        return None
    uniform, = struct.unpack(">I", data[stsz[0] + 4:stsz[0] + 8])
    n = struct.unpack(">I", data[stsz[0] + 8:stsz[0] + 12])[0]
    sizes = np.full(n, uniform, np.int64) if uniform else np.array(
        [v[0] for v in _table(data, stsz, "I", skip=4)], np.int64)
    wide = data[chunks[0] - 4:chunks[0]] == b"co64"
    offsets = [v[0] for v in _table(data, chunks, "Q" if wide else "I")]
    per_chunk = _table(data, stsc, "III")
    starts = np.empty(n, np.int64)
    k = 0
    for c, offset in enumerate(offsets, start=1):
        count = next(spc for first, spc, _ in reversed(per_chunk) if first <= c)
        for _ in range(count):
            if k >= n:
                break
            starts[k] = offset
            offset += int(sizes[k])
            k += 1
    deltas = np.repeat([d for _, d in _table(data, stts, "II")],
                       [c for c, _ in _table(data, stts, "II")]).astype(np.int64)
    dts = np.concatenate([[0], np.cumsum(deltas)[:-1]])[:n]
    ctts = _child(data, *stbl, "ctts")
    comp = np.zeros(n, np.int64)
    if ctts:
        signed = data[ctts[0]] == 1
        rows = _table(data, ctts, "Ii" if signed else "II")
        comp = np.repeat([o for _, o in rows], [c for c, _ in rows]).astype(np.int64)[:n]
    shift = 0
    elst = _path(data, trak_s, trak_e, "edts", "elst")
    if elst:
        version = data[elst[0]]
        rows = _table(data, elst, "QqHH" if version == 1 else "IiHH")
        media = [r[1] for r in rows if r[1] >= 0]
        shift = media[0] if media else 0
    pts = (dts + comp - shift) / float(timescale)
    order = np.argsort(starts, kind="stable")
    return Timeline(starts[order], (starts + sizes)[order], pts[order], size)


@lru_cache(maxsize=512)
def _cached(path: str, mtime_ns: int, size: int) -> Timeline | None:
    with open(path, "rb") as f:
        head = f.read(min(size, 1 << 20))  # +faststart: the index is in the first bytes
    try:
        return parse(head, size)
    except (struct.error, ValueError, IndexError, StopIteration):
        return None


def timeline(path: Path) -> Timeline | None:
    """The video file's timeline (cached while the file is unchanged), or None."""
    stat = path.stat()
    return _cached(str(path), stat.st_mtime_ns, stat.st_size)
