"""Clip sets: selection, browser-ready video, manifest contract, pixel-true projection, resume."""

import json
import os
import re
import subprocess
import sys

import imageio_ffmpeg
import numpy as np
import pytest
from click.testing import CliRunner

from legible.cli import main
from training import video
from training.clips import build_clip_set, build_track_set, clip_frames, make_job
from training.config import EnvConfig, RenderConfig
from training.controllers import ScriptedController
from training.participant_view import workspace_crop
from training.sources import Source, clip_id, select
from training.video import RenderError, probe

CLIP_FIELDS = {"id", "file", "method", "category", "scenario_seed", "scenario_index",
               "true_goal", "goals_world", "goals_px", "motion_start_s", "duration_s",
               "n_frames", "path_length_total", "frames"}

#: The module's clip set: smaller than the default frames, which the demo renders.
SET_RENDER = RenderConfig(width=320, height=240)


@pytest.fixture(scope="module")
def clip_set(tmp_path_factory):
    """A scripted-controller set of 3 categories x 3 clips at 320x240, two workers (the
    default 640x480 frames are checked against the projection below, and the demo renders
    at that size)."""
    out = tmp_path_factory.mktemp("clips")
    source = Source("scripted", "controller:scripted", ScriptedController)
    manifest = build_clip_set([source], "ci", out, per_category=3, seed=0, workers=2,
                              render=SET_RENDER)
    return out / "ci", manifest.model_dump(mode="json", by_alias=True)


def green_pixels(frame):
    """The goal balls' pixels in an RGB frame (ints): clearly more green than red and blue."""
    return (frame[..., 1] > frame[..., 0] + 40) & (frame[..., 1] > frame[..., 2] + 40)


def decode(path, width, height):
    gen = imageio_ffmpeg.read_frames(str(path))
    next(gen)
    return [np.frombuffer(f, np.uint8).reshape(height, width, 3).astype(int) for f in gen]


def test_manifest_follows_the_contract(clip_set):
    folder, manifest = clip_set
    on_disk = json.loads((folder / "manifest.json").read_text())
    assert on_disk["clips"] == manifest["clips"]
    s = manifest["set"]
    assert {"name", "created", "fps", "width", "height", "camera", "env_config_hash"} <= set(s)
    assert {"position", "look_at", "intrinsics"} <= set(s["camera"])
    assert s["env_config_hash"] == EnvConfig().config_hash()
    assert len(manifest["clips"]) == 9
    assert sorted(c["category"] for c in manifest["clips"]) == sorted(
        ["same_side", "different_side", "middle"] * 3)
    for clip in manifest["clips"]:
        assert set(clip) >= CLIP_FIELDS
        frames = clip["frames"]
        assert len(frames) == clip["n_frames"]
        t = np.array([f["t"] for f in frames])
        np.testing.assert_allclose(np.diff(t), 1 / s["fps"], atol=1e-6)  # constant rate
        path = np.array([f["path_length"] for f in frames])
        assert (np.diff(path) >= 0).all() and path[-1] == pytest.approx(clip["path_length_total"])
        # still at the start: nothing moves before motion_start_s
        still = t < clip["motion_start_s"] - 1e-9
        assert still.any() and np.ptp(path[still]) == 0
        # arrival: the tip ends within 5 cm of the true goal
        tip = np.array(frames[-1]["ee_world"])
        assert np.linalg.norm(tip - np.array(clip["goals_world"][clip["true_goal"]])) < 0.05


def test_videos_are_browser_ready(clip_set):
    folder, manifest = clip_set
    for clip in manifest["clips"]:
        info = probe(folder / clip["file"])
        assert (info.codec, info.pix_fmt) == ("h264", "yuv420p")
        assert info.profile.startswith("High")
        assert info.fps == manifest["set"]["fps"]
        assert (info.width, info.height) == (SET_RENDER.width, SET_RENDER.height)
        assert info.frames == clip["n_frames"]
        assert info.moov_before_mdat  # +faststart


def test_file_names_are_opaque(clip_set):
    """A file's name is the hash of the clip's inputs (`clip_id`: source, scenario, env and
    render settings) and nothing else: hex digits only, so no method, category or goal can be
    spelled in it; recomputed here from the manifest's own fields."""
    folder, manifest = clip_set
    source = Source("scripted", "controller:scripted", ScriptedController)
    for clip in manifest["clips"]:
        key = f"{clip['scenario_seed']}/{clip['category']}/{clip['scenario_index']}"
        assert clip["id"] == clip_id(source, key, EnvConfig(), SET_RENDER)
        assert clip["file"] == f"{clip['id']}.mp4" and re.fullmatch(r"[0-9a-f]{20}", clip["id"])


@pytest.mark.parametrize("crop", [None, "workspace"])
def test_projection_matches_the_rendered_pixels(crop):
    """In rendered frames (before encoding: chroma subsampling blurs colour edges by a
    pixel or two), green ball centroids lie within 3 px of goals_px and the red tool's tip
    within 3 px of ee_px. Pixel (i, j) covers [i, i+1) x [j, j+1), so its centre is +0.5.
    Also for a cropped frame, whose camera MuJoCo renders from its intrinsics."""
    env, render = EnvConfig(), RenderConfig()
    if crop:
        render = RenderConfig(crop=workspace_crop(env, render))
    source = Source("scripted", "controller:scripted", ScriptedController)
    episodes, _ = select(source, env, seed=0, per_category=3)
    checked_goals = checked_tips = 0
    for ep in episodes:
        t, _, camera, ee, frames = clip_frames(make_job(source, ep, env, render, "."), every=15)
        # Every frame's tip position is there before a single frame is rendered, also for
        # the frames that `every` skips: the track follows the recorded episode.
        assert len(ee) == len(t) and np.isfinite(ee).all() and (np.abs(ee).sum(axis=1) > 0).all()
        np.testing.assert_allclose(ee[0], ep.ee[0], atol=1e-6)
        np.testing.assert_allclose(ee[-1], ep.ee[-1], atol=1e-6)
        goals_px = camera.project(ep.scenario.goals)
        for k, f in zip(range(0, len(t), 15), frames):
            f = f.astype(int)
            if k == 0:
                green = green_pixels(f)
                pts = np.argwhere(green)[:, ::-1] + 0.5
                for g in goals_px:
                    near = pts[np.linalg.norm(pts - g, axis=1) < 20]
                    if len(near) < 250:  # partly hidden behind the arm
                        continue
                    assert np.linalg.norm(near.mean(axis=0) - g) <= 3.0
                    checked_goals += 1
            red = (f[..., 0] > f[..., 1] + 60) & (f[..., 0] > f[..., 2] + 60)
            pts = np.argwhere(red)[:, ::-1] + 0.5
            if len(pts) < 40:
                continue  # the tool is hidden behind the gripper from this side
            tip = camera.project(ee[k])
            assert np.linalg.norm(pts - tip, axis=1).min() <= 3.0  # the tip is on the tool ...
            far = pts[np.argmax(np.linalg.norm(pts - tip, axis=1))]
            axis = (tip - far) / np.linalg.norm(tip - far)
            # ... at its end, give or take the cone's rim: its radius in pixels at the tip's
            # depth (the drawn tool is RenderConfig.tool_radius thick)
            depth = (camera.position - ee[k]) @ camera.rotation[:, 2]
            rim = camera.focal_px * render.tool_radius / depth
            assert ((pts - far) @ axis - np.linalg.norm(tip - far)).max() <= max(3.0, rim)
            checked_tips += 1
    assert checked_goals >= 15 and checked_tips >= 20


def test_a_workspace_crop_renders_the_balls_bigger():
    """The crop zooms the camera: every pixel distance grows by 1 / (R - L), and the balls
    cover that factor squared more pixels, in the frames as rendered."""
    env, full = EnvConfig(), RenderConfig()
    box = workspace_crop(env, full)
    cropped = RenderConfig(crop=box)
    zoom = 1 / (box[2] - box[0])
    assert 1.25 < zoom < 1.5 and box[2] - box[0] == pytest.approx(box[3] - box[1], abs=1e-5)
    source = Source("scripted", "controller:scripted", ScriptedController)
    (ep, *_), _ = select(source, env, seed=3, per_category=1)
    seen = {}
    for name, render in (("full", full), ("cropped", cropped)):
        _, _, camera, _, frames = clip_frames(make_job(source, ep, env, render, "."), every=10**6)
        f = next(frames).astype(int)
        green = green_pixels(f)
        goals = camera.project(ep.scenario.goals)
        assert ((goals >= 0) & (goals < [render.width, render.height])).all()  # all in view
        seen[name] = (goals, green.sum())
    (g_full, a_full), (g_crop, a_crop) = seen["full"], seen["cropped"]
    spread = lambda g: np.linalg.norm(g[:, None] - g[None], axis=-1)  # noqa: E731
    np.testing.assert_allclose(spread(g_crop), zoom * spread(g_full), rtol=1e-9)
    assert a_crop / a_full == pytest.approx(zoom**2, rel=0.12)


def test_a_crop_keeps_the_video_shape():
    with pytest.raises(ValueError, match="aspect ratio"):
        RenderConfig(crop=(0.0, 0.0, 1.0, 0.5))
    with pytest.raises(ValueError, match="right must exceed left"):
        RenderConfig(crop=(0.5, 0.0, 0.5, 0.0))
    # clips rendered before the option existed keep their ids
    assert "crop" not in RenderConfig().identity()


def test_anti_aliasing_is_in_a_clips_identity_only_when_it_is_not_the_default():
    """Clips rendered before the option existed keep their ids; a draft's differ."""
    assert "antialias" not in RenderConfig().identity()
    assert RenderConfig(antialias=0).identity()["antialias"] == 0
    with pytest.raises(ValueError, match="antialias"):
        RenderConfig(antialias=17)


def test_manifest_pixels_are_the_camera_projection(clip_set):
    """ee_px and goals_px follow from ee_world / goals_world and the set's camera alone."""
    _, manifest = clip_set
    cam = manifest["set"]["camera"]
    pos, target = np.array(cam["position"]), np.array(cam["look_at"])
    forward = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    f, cx, cy = cam["intrinsics"]["fx"], cam["intrinsics"]["cx"], cam["intrinsics"]["cy"]

    def project(p):
        rel = np.asarray(p) - pos
        depth = rel @ forward
        return np.stack([cx + f * (rel @ right) / depth,
                         cy - f * (rel @ np.cross(right, forward)) / depth], axis=-1)

    for clip in manifest["clips"]:
        np.testing.assert_allclose(project(clip["goals_world"]), clip["goals_px"], atol=0.01)
        ee = np.array([fr["ee_world"] for fr in clip["frames"]])
        px = np.array([fr["ee_px"] for fr in clip["frames"]])
        np.testing.assert_allclose(project(ee), px, atol=0.01)


def test_resume_renders_nothing_when_inputs_are_unchanged(clip_set, tmp_path):
    folder, manifest = clip_set
    mtimes = {c["file"]: (folder / c["file"]).stat().st_mtime_ns for c in manifest["clips"]}
    source = Source("scripted", "controller:scripted", ScriptedController)
    again = build_clip_set([source], "ci", folder.parent, per_category=3, seed=0, workers=1,
                           render=SET_RENDER)
    assert [c.id for c in again.clips] == [c["id"] for c in manifest["clips"]]
    assert {c.file: (folder / c.file).stat().st_mtime_ns for c in again.clips} == mtimes

    def no_recording():
        raise AssertionError("a complete clip set records no episode again")

    # a complete set is recognised from its manifest alone: no episode is recorded again
    unchanged = Source("scripted", "controller:scripted", no_recording)
    assert build_clip_set([unchanged], "ci", folder.parent, per_category=3, seed=0,
                          render=SET_RENDER).clips == again.clips
    # one clip gone: the selection runs again and renders only that clip
    gone = folder / again.clips[4].file
    gone.unlink()
    with pytest.raises(AssertionError, match="records no episode"):
        build_clip_set([unchanged], "ci", folder.parent, per_category=3, seed=0,
                       render=SET_RENDER)
    rebuilt = build_clip_set([source], "ci", folder.parent, per_category=3, seed=0, workers=1,
                             render=SET_RENDER)
    assert [c.id for c in rebuilt.clips] == [c["id"] for c in manifest["clips"]]
    assert gone.exists()
    assert {c.file: (folder / c.file).stat().st_mtime_ns for c in rebuilt.clips
            if c.file != gone.name} == {f: t for f, t in mtimes.items() if f != gone.name}


class _FailsOnOddScenarios(ScriptedController):
    """Stands still on odd-numbered scenarios, so they time out and must be skipped."""

    def act(self, batch, active=None):
        out = super().act(batch, active)
        odd = np.array([sc.index % 2 == 1 for sc in batch.scenarios])
        out[odd] = 0.0
        return out


def test_failures_are_skipped_and_listed(tmp_path):
    """The selection's record of what it skipped (a tracks-only manifest: the same
    selection and manifest as a rendered set's, without the videos)."""
    source = Source("flaky", "controller:flaky", _FailsOnOddScenarios)
    manifest = build_track_set([source], tmp_path / "s.json", per_category=2,
                               seed=0).model_dump(mode="json", by_alias=True)
    for category in ("same_side", "different_side", "middle"):
        chosen = [c["scenario_index"] for c in manifest["clips"] if c["category"] == category]
        skipped = {s["scenario_index"] for s in manifest["skipped"] if s["category"] == category}
        assert len(chosen) == 2 and not any(i % 2 for i in chosen)
        # every scenario before the last chosen one is either chosen or listed as skipped
        assert skipped == set(range(max(chosen) + 1)) - set(chosen)
        assert 1 in skipped
    assert {s["reason"] for s in manifest["skipped"]} <= {"timeout", "collision"}


def test_render_command(tmp_path):
    result = CliRunner().invoke(main, ["render", "--controller", "scripted", "--set", "p",
                                       "--per-category", "1", "--seed", "5", "--width", "160",
                                       "--height", "120", "--antialias", "0", "--workers", "1",
                                       "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "p" / "manifest.json").read_text())
    assert len(manifest["clips"]) == 3 and manifest["set"]["width"] == 160
    assert manifest["set"]["seed"] == 5
    # --crop workspace: the camera zooms in (narrower view, principal point moved)
    cropped = CliRunner().invoke(main, ["render", "--controller", "scripted", "--set", "c",
                                        "--per-category", "1", "--seed", "5", "--width", "160",
                                        "--height", "120", "--antialias", "0", "--workers", "1",
                                        "--crop", "workspace", "--out", str(tmp_path)])
    assert cropped.exit_code == 0, cropped.output
    zoomed = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert zoomed["set"]["camera"]["fovy_deg"] < 40 < manifest["set"]["camera"]["fovy_deg"]
    assert zoomed["set"]["camera"]["intrinsics"]["cy"] != 60
    assert [c["scenario_index"] for c in zoomed["clips"]] == [
        c["scenario_index"] for c in manifest["clips"]]  # the same scenes, framed closer
    for bad, says in (("0.1,0.1,0.5", "four numbers"), ("0,0,1,0.5", "aspect ratio"),
                      ("wide", "could not convert")):
        refused = CliRunner().invoke(main, ["render", "--controller", "scripted", "--set", "x",
                                            "--crop", bad, "--out", str(tmp_path)])
        assert refused.exit_code == 2 and says in refused.output, refused.output
    refused = CliRunner().invoke(main, ["render", "--controller", "scripted", "--set", "x",
                                        "--antialias", "17", "--out", str(tmp_path)])
    assert refused.exit_code == 2 and "--antialias" in refused.output, refused.output
    # Without --seed a secret one is drawn, kept in the manifest only, and reused on resume.
    small = ["--per-category", "1", "--width", "160", "--height", "120", "--antialias", "0",
             "--workers", "1"]
    secret = CliRunner().invoke(main, ["render", "--controller", "scripted", "--set", "s",
                                       *small, "--out", str(tmp_path)])
    assert secret.exit_code == 0, secret.output
    drawn = json.loads((tmp_path / "s" / "manifest.json").read_text())["set"]["seed"]
    assert str(drawn) not in secret.output
    again = CliRunner().invoke(main, ["render", "--controller", "scripted", "--set", "s",
                                      *small, "--out", str(tmp_path)])
    assert again.exit_code == 0
    assert json.loads((tmp_path / "s" / "manifest.json").read_text())["set"]["seed"] == drawn
    result = CliRunner().invoke(main, ["render", "--controller", "x=unknown", "--set", "p",
                                       "--out", str(tmp_path)])
    assert result.exit_code == 2 and "unknown controller 'unknown'" in result.output


def _cli_without(libraries: set[str], args: list[str], **env: str):
    """Run the CLI in a fresh interpreter in which ctypes finds none of `libraries`."""
    code = ("import ctypes.util, sys\n"
            f"hidden = {sorted(libraries)!r}\n"
            "real = ctypes.util.find_library\n"
            "ctypes.util.find_library = lambda name: None if name in hidden else real(name)\n"
            "from legible.cli import main\n"
            "sys.argv = ['legible', *sys.argv[1:]]\n"
            "main()\n")
    environ = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | env
    return subprocess.run([sys.executable, "-c", code, *args], env=environ, capture_output=True,
                          text=True, timeout=300)


def test_render_without_opengl_says_what_to_install(tmp_path):
    args = ["render", "--controller", "scripted", "--set", "x", "--per-category", "1",
            "--seed", "0", "--out", str(tmp_path)]
    bare = _cli_without({"EGL", "OSMesa"}, args)
    assert bare.returncode == 1, bare.stderr
    assert "no off-screen OpenGL found" in bare.stderr and "apt-get install" in bare.stderr
    assert "Traceback" not in bare.stderr
    forced = _cli_without({"EGL", "OSMesa"}, args, MUJOCO_GL="egl")
    assert forced.returncode == 1 and "MUJOCO_GL=egl, but EGL is not installed" in forced.stderr
    # Without EGL the OSMesa fallback is chosen before mujoco is imported (MuJoCo reads
    # MUJOCO_GL at import, so choosing later would be too late).
    code = ("import ctypes.util, os, sys\n"
            "ctypes.util.find_library = lambda n: 'libOSMesa.so' if n == 'OSMesa' else None\n"
            "from training.video import select_gl_backend\n"
            "print(select_gl_backend(), os.environ['MUJOCO_GL'], 'mujoco' in sys.modules)\n")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["osmesa", "osmesa", "False"], out.stderr
    assert not (tmp_path / "x").exists()  # nothing was written


def test_missing_opengl_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(video.ctypes.util, "find_library", lambda name: None)
    with pytest.raises(RenderError, match="apt-get install"):
        video.select_gl_backend()


def test_ctrl_c_stops_a_render_at_once_and_the_rerun_renders_only_the_rest(tmp_path):
    """SIGINT to the process group of a `legible render` on two workers (what a terminal's
    Ctrl-C does; no --seed, so a secret one is drawn), once a clip is encoded, with both
    workers in the middle of a clip of several seconds (640x480): it exits within 10 s,
    saying how to go on, the clips being encoded are abandoned (no partial file, no clip
    finished after the signal), every finished one is kept, and the same command renders
    only the rest, on the same scenario seed."""
    import signal
    import time

    args = [sys.executable, "-m", "legible.cli", "render", "--controller", "scripted", "--set",
            "s", "--per-category", "2", "--workers", "2", "--out", str(tmp_path)]
    folder = tmp_path / "s"
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)

    def encoded() -> int:
        return len([p for p in folder.glob("*.mp4") if ".partial" not in p.name])

    deadline = time.monotonic() + 300
    while encoded() < 1 or len(list(folder.glob("*.partial.mp4"))) < 2:
        assert first.poll() is None, first.communicate()[1][-2000:]
        assert time.monotonic() < deadline
        time.sleep(0.05)
    before = encoded()
    signalled = time.monotonic()
    os.killpg(first.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    _, err = first.communicate(timeout=300)
    stopped_after = time.monotonic() - signalled
    assert first.returncode == 130 and "renders the rest" in err, err[-2000:]
    assert stopped_after < 10, stopped_after
    kept = {p.name: p.read_bytes() for p in folder.glob("*.mp4") if ".partial" not in p.name}
    # the two clips being encoded were abandoned, not finished (one may have been renamed
    # into place in the instant between the count and the signal)
    assert before <= len(kept) <= before + 1 and not (folder / "manifest.json").exists()
    assert not list(folder.glob("*.partial.mp4"))
    assert oct((folder / ".pending-seed").stat().st_mode)[-3:] == "600"
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    manifest = json.loads((folder / "manifest.json").read_text())
    assert len(manifest["clips"]) == 6 and not (folder / ".pending-seed").exists()
    assert f"{6 - len(kept)}/{6 - len(kept)}" in again.stderr  # the bar counted the rest only
    # the finished clips are kept as they were (the set's padding, appended when it is
    # complete, is all that changes in them: a size names no clip)
    assert all((folder / name).read_bytes()[:len(old)] == old for name, old in kept.items())
    assert len({(folder / name).stat().st_size for name in kept}) == 1
    assert not list(folder.glob("*.partial.mp4"))
