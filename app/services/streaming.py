"""How much of a clip a participant may have fetched by now: pure functions, so the rule can
be tested with numbers (the media route applies it).

A participant's player needs the file's head (the MP4 index and the first frame) at once and
then the bytes of each moment shortly before it plays. So at `elapsed` seconds after the page
was served the allowance is the head plus the share of the file that `elapsed + lead_s` of
playback covers. Bytes are not spread evenly over time in H.264 (the first frame is the
biggest), which the head absorbs.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


class RangeRefused(ValueError):
    """A Range header the server does not serve (answered 416)."""


@dataclass(frozen=True)
class StreamPolicy:
    #: Served at any time: the MP4 index (+faststart puts it first) and the first frame.
    head_bytes: int = 65_536
    #: How far ahead of real-time playback the allowance runs.
    lead_s: float = 1.5

    def allowance(self, size: int, clip_s: float, elapsed_s: float) -> int:
        """Bytes of a `size`-byte, `clip_s`-second clip servable `elapsed_s` after the page."""
        share = (max(elapsed_s, 0.0) + self.lead_s) / max(clip_s, 1e-3)
        return int(min(size, self.head_bytes + size * share))

    def wait(self, start: int, size: int, clip_s: float, elapsed_s: float) -> float:
        """Seconds until byte `start` is servable (0: now)."""
        if start < self.allowance(size, clip_s, elapsed_s):
            return 0.0
        needed = (start + 1 - self.head_bytes) / size * clip_s - self.lead_s
        return max(0.0, needed - elapsed_s)


#: At most 18 digits per position (a video is far below 10^18 bytes): Python refuses to turn
#: a string of over 4,300 digits into an int, which made a long one a 500.
_RANGE = re.compile(r"^bytes=(\d{1,18})-(\d{0,18})$")


def byte_range(header: str | None, size: int) -> tuple[int, int]:
    """The (first, last) byte a Range header asks for; no header: the whole file.

    One range from a given start only: a suffix range (`bytes=-N`) asks for the end of the
    clip first, and several ranges at once are something no video player sends.
    """
    if not header:
        return 0, size - 1
    match = _RANGE.match(header.strip())
    if match is None:
        raise RangeRefused("only one byte range from a given start (bytes=START-[END]) is served")
    start = int(match.group(1))
    end = int(match.group(2)) if match.group(2) else size - 1
    if start >= size or end < start:
        raise RangeRefused(f"the range lies outside the video ({size} bytes)")
    return start, min(end, size - 1)
