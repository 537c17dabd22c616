"""No frame ahead of playback in what a client holds (study integrity).

A clip's last frames show the tool at the true goal. The server serves the MP4's index and
first frame at once and then, by the file's own sample table (app/services/mp4.py), only
the bytes of frames that play by `elapsed + lead`: these tests decode what a client holds
at each moment with ffmpeg and check that no later frame is decodable, on real rendered
clips, as the pure rule gives it and over HTTP against a real server."""

import re
import subprocess
import time

import httpx
import imageio_ffmpeg
import pytest
from server_fixtures import free_port, start, start_server, view_of

from app.services import mp4
from app.services.streaming import StreamPolicy

LEAD = 0.5
EPS = 1e-6
#: How far before the limit a B-frame may still lack its reference (x264: up to 3 B-frames
#: between references, at the test clips' 15 frames/s).
REORDER_S = 5 / 15


def decoded_times(data: bytes, tmp_path) -> list[float]:
    """Presentation times (s) of every frame ffmpeg can decode from these bytes."""
    path = tmp_path / "held.mp4"
    path.write_bytes(data)
    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "info", "-i", str(path),
                          "-vf", "showinfo", "-f", "null", "-"], capture_output=True, text=True)
    return [float(t) for t in re.findall(r"pts_time:\s*([0-9.]+)", out.stderr)]


def test_the_timeline_is_the_files_own(clips_root):
    clip = next(clips_root.glob("*/*.mp4"))
    tl = mp4.timeline(clip)
    assert tl is not None and tl.size == clip.stat().st_size
    assert all(a < b for a, b in zip(tl.starts, tl.starts[1:]))  # file order
    assert tl.head == tl.ends[0] < tl.size  # the index and the first frame
    frame = 1 / 15
    assert sorted(tl.pts) == pytest.approx([k * frame for k in range(len(tl.pts))], abs=1e-6)


@pytest.mark.parametrize("elapsed", [0.0, 0.4, 1.0, 2.0, 3.5])
def test_no_frame_after_playback_plus_lead_is_decodable(clips_root, tmp_path, elapsed):
    policy = StreamPolicy(lead_s=LEAD)
    clips = sorted(clips_root.glob("*/*.mp4"))[:3]
    assert len(clips) == 3  # a glob that finds nothing would check nothing
    for clip in clips:
        data = clip.read_bytes()
        tl = mp4.timeline(clip)
        held = data[:policy.timed_allowance(tl, elapsed)]
        times = decoded_times(held, tmp_path)
        assert times, f"{clip.name}: the first frame must be decodable at once"
        assert max(times) <= max(elapsed + LEAD, tl.pts.min()) + EPS, clip.name
        # and the client is not starved: every frame up to the limit is there, but for the
        # last few B-frames, which wait for a reference frame that plays after the limit
        due = [t for t in tl.pts if t <= elapsed + LEAD - REORDER_S]
        assert len(times) >= len(due), clip.name


def test_a_client_right_after_the_page_holds_no_later_frame(settings, study_id, tmp_path):
    port = free_port()
    proc = start_server(settings, port, LEGIBLE_VIDEO_LEAD_S=str(LEAD))
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", follow_redirects=True,
                          timeout=30) as c:
            began = time.monotonic()
            view = view_of(start(c, "FRAMES1").text)
            held = c.get(view["video"], headers={"Range": "bytes=0-"}).content
            elapsed = time.monotonic() - began  # at most this long since the page
        times = decoded_times(held, tmp_path)
        assert times and max(times) <= elapsed + LEAD + EPS
    finally:
        proc.terminate()
        proc.wait(20)
