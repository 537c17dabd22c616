"""How much of a clip a participant may have fetched by now: pure functions, so the rule can
be tested with numbers (the media route applies it).

A participant's player needs the file's head (the MP4 index and the first frame) at once and
then the bytes of each moment shortly before it plays. Where the file's index can be read
(app/services/mp4.py, every clip `legible render` writes), the allowance at `elapsed`
seconds after the page was served is exactly the bytes of the frames that play by
`elapsed + lead_s`, in file order (`timed_allowance`). Otherwise it is a fixed head plus
the share of the file that `elapsed + lead_s` of playback covers (`allowance`): bytes are
not spread evenly over time in H.264, so that rule can hand out a later frame early.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from app.services.mp4 import Timeline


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

    # -- by the file's own index (app/services/mp4.py), where it can be read ---------------
    def timed_allowance(self, timeline: Timeline, elapsed_s: float) -> int:
        """Bytes servable `elapsed_s` after the page: the index and the first frame, then
        every sample up to (not including) the first one in the file that plays after
        `elapsed_s + lead_s`, so no frame later than that is in what the client holds."""
        limit = max(elapsed_s, 0.0) + self.lead_s
        k = int(np.searchsorted(timeline.played_by, limit, side="right"))
        allowed = int(timeline.starts[k]) if k < len(timeline.starts) else timeline.size
        return max(timeline.head, allowed)

    def timed_wait(self, timeline: Timeline, start: int, elapsed_s: float) -> float:
        """Seconds until byte `start` is servable by `timed_allowance` (0: now)."""
        if start < self.timed_allowance(timeline, elapsed_s):
            return 0.0
        j = int(np.searchsorted(timeline.starts, start, side="right")) - 1  # its sample
        needed = float(timeline.played_by[min(j, len(timeline.starts) - 1)]) - self.lead_s
        return max(0.0, needed - elapsed_s) + 1e-3  # just past it, so the next check holds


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
