"""Building a clip set: `clips/<set>/manifest.json` plus one opaque `<id>.mp4` per clip.

1. Selection (paper §IV-A, training/sources.py): per method and category, the first
   `per_category` scenarios of the deterministic sequence on which the method succeeds;
   failures before the last chosen one are listed under `skipped` with their reason. Every
   method walks the same sequence, so methods are compared on the same scenarios wherever
   all of them succeed.
2. Rendering, in worker processes: each clip replays its recorded joint trajectory at a
   constant frame rate (linear interpolation between control steps), holding still for
   `hold_start_s` before the motion and `hold_end_s` after arrival; per frame the manifest
   gets `t` (video seconds), `ee_world`, `ee_px` and the cumulative `path_length`.
3. Resume: a clip's id hashes all of its inputs (method source, scenario, env config,
   render settings). A clip already in the manifest with its file present is kept, not
   rendered again. The manifest is written atomically (temporary file, then rename).

Clip ids (and so file names) reveal neither the method, the category nor the goal.
"""

from __future__ import annotations

import concurrent.futures as futures
import dataclasses
import datetime as dt
import itertools
import multiprocessing
import os
from collections.abc import Callable, Collection
from pathlib import Path

import numpy as np

from contracts import methods
from contracts.manifest import Clip, ClipSet, Manifest, Skipped
from contracts.names import PRACTICE
from contracts.resources import write_private
from training.config import CATEGORIES, EnvConfig, RenderConfig
from training.participant_view import participant_model, scene_camera
from training.recording import Episode
from training.sources import Source, clip_id, scripted_source, select


def build_practice_set(folder: Path, seed: int, render: RenderConfig | None = None,
                       progress=None, keep: Collection[str] = ()) -> Manifest:
    """The practice set a study opens with: one scripted reach per category, from scenario
    seed `seed` (keep it apart from the study set's so no practice scene is a study scene)."""
    return build_clip_set([scripted_source(PRACTICE)], PRACTICE, folder, per_category=1,
                          seed=seed, render=render, workers=1, progress=progress, keep=keep)


# -- worker side ----------------------------------------------------------------------------
_worker: dict = {}


def _init_worker(extra_methods: tuple = ()) -> None:
    """A render worker: its GL backend chosen, the driver's run-time methods registered
    (contracts/methods.py `extras`), and deaf to Ctrl-C, which the driver handles (it
    cancels the clips not begun and ends its workers, abandoning the clips being
    encoded; `_render_all`)."""
    import signal

    from training.video import select_gl_backend

    methods.adopt(extra_methods)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    select_gl_backend()


def _frame_qpos(episode_qpos: np.ndarray, control_period: float, render: RenderConfig):
    """Joint configurations at every video frame, and the frame times (video seconds)."""
    steps = len(episode_qpos) - 1
    duration = steps * control_period
    total = render.hold_start_s + duration + render.hold_end_s
    t = np.arange(int(np.floor(total * render.fps + 1e-9)) + 1) / render.fps
    s = np.clip((t - render.hold_start_s) / control_period, 0, steps)
    k = np.minimum(np.floor(s).astype(int), max(steps - 1, 0))
    w = (s - k)[:, None]
    q = episode_qpos[k] * (1 - w) + episode_qpos[np.minimum(k + 1, steps)] * w
    return t, q, duration


def _scene(env: EnvConfig, render: RenderConfig) -> dict:
    """The worker's participant scene for these settings (model, data, index), built once."""
    import mujoco

    from training.scene import SceneIndex
    from training.tool_xray import ToolXray

    key = (env.config_hash(), dataclasses.replace(render, shadows=False))
    if _worker.get("key") != key:
        model = participant_model(env, render)
        _worker.clear()
        _worker.update(key=key, model=model, data=mujoco.MjData(model), index=SceneIndex(model),
                       xray=ToolXray(model, render.hidden_tool_opacity))
    return _worker


def _renderer(scene: dict, render: RenderConfig):
    """The worker's off-screen renderer on `scene`'s model (made at the first clip)."""
    import mujoco

    if scene.get("renderer") is None or scene.get("shadows") != render.shadows:
        renderer = mujoco.Renderer(scene["model"], height=render.height, width=render.width)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = render.shadows
        scene.update(renderer=renderer, shadows=render.shadows)
    return scene["renderer"]


def clip_motion(job: dict):
    """A clip's motion at the video's frame rate, by kinematics alone (no rendering).

    Returns (frame times in video seconds, motion duration, camera, ee (F, 3) every
    frame's tool tip, qpos (F, 7) every frame's joints)."""
    import mujoco

    from training.video import camera_from

    env = EnvConfig.from_dict(job["env"])
    render = RenderConfig(**job["render"])
    scene = _scene(env, render)
    model, data, idx = scene["model"], scene["data"], scene["index"]
    data.mocap_pos[idx.goal_mocap] = np.asarray(job["goals"], float)
    t, q, duration = _frame_qpos(np.asarray(job["qpos"], float), env.physics.control_period, render)
    ee = np.zeros((len(t), 3))
    for i, qi in enumerate(q):
        data.qpos[idx.qpos_adr] = qi
        mujoco.mj_kinematics(model, data)
        ee[i] = data.site_xpos[idx.tool_tip]
    data.qpos[idx.qpos_adr] = q[0]
    mujoco.mj_forward(model, data)
    camera = camera_from(model, data, idx.camera, render.width, render.height, render.crop)
    return t, duration, camera, ee, q


def clip_frames(job: dict, every: int = 1):
    """Render a clip's frames (RGB arrays), lazily, in order; every `every`-th frame only
    when asked (previews, checks).

    Returns (frame times in video seconds, motion duration, camera, ee, frame iterator);
    `ee` (F, 3) is every frame's tool-tip position, complete before any frame is rendered
    (kinematics only, so it costs nothing beside the rendering).
    """
    import mujoco

    t, duration, camera, ee, q = clip_motion(job)
    render = RenderConfig(**job["render"])
    scene = _scene(EnvConfig.from_dict(job["env"]), render)
    renderer = _renderer(scene, render)
    model, data, idx, xray = scene["model"], scene["data"], scene["index"], scene["xray"]

    def frames():
        for i in range(0, len(q), every):
            data.qpos[idx.qpos_adr] = q[i]
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera=idx.camera)
            yield xray.apply(renderer.render(), data, camera)

    return t, duration, camera, ee, frames()


def clip_record(job: dict, t, duration: float, camera, ee, file: str, n_frames: int) -> Clip:
    """The manifest record of one clip from its motion (a rendered clip's and a track's)."""
    goals = np.asarray(job["goals"], float)
    step = np.r_[0.0, np.linalg.norm(np.diff(ee, axis=0), axis=1)]
    path_length = np.cumsum(step)
    ee_px = camera.project(ee)
    return Clip(
        id=job["id"], file=file, method=job["method"], category=job["category"],
        scenario_seed=job["scenario_seed"], scenario_index=job["scenario_index"],
        true_goal=job["true_goal"], goals_world=goals.tolist(),
        goals_px=camera.project(goals).round(2).tolist(),
        motion_start_s=RenderConfig(**job["render"]).hold_start_s,
        duration_s=round(duration, 6), n_frames=n_frames,
        path_length_total=round(float(path_length[-1]), 6),
        frames=[{"t": round(float(ti), 6), "ee_world": e.round(6).tolist(),
                 "ee_px": p.round(2).tolist(), "path_length": round(float(L), 6)}
                for ti, e, p, L in zip(t, ee, ee_px, path_length)])


def partial_path(job: dict) -> Path:
    """Where a clip is encoded before it is renamed into place, complete."""
    path = Path(job["path"])
    return path.with_name(path.stem + ".partial.mp4")


def render_clip(job: dict) -> Clip:
    """Render and encode one clip; returns its manifest record (runs in a worker)."""
    from training.video import encode

    render = RenderConfig(**job["render"])
    t, duration, camera, ee, frames = clip_frames(job)
    path, tmp = Path(job["path"]), partial_path(job)
    count = encode(frames, tmp, render.width, render.height, render.fps, render.crf)
    os.replace(tmp, path)
    return clip_record(job, t, duration, camera, ee, path.name, count)


def rendered_clip(job: dict) -> Clip:
    """The record of a clip whose video is already on disk (a render stopped after encoding
    it): its file is only ever renamed into place complete, and its name hashes every input,
    so the motion, recomputed by kinematics, is the one it shows."""
    t, duration, camera, ee, _ = clip_motion(job)
    return clip_record(job, t, duration, camera, ee, Path(job["path"]).name, len(t))


def track_clip(job: dict) -> Clip:
    """A clip's manifest record with no video (`file` empty): what `legible evaluate
    --tracks` writes, for measuring legibility without rendering."""
    t, duration, camera, ee, _ = clip_motion(job)
    return clip_record(job, t, duration, camera, ee, "", len(t))


# -- driver -----------------------------------------------------------------------------------
def make_job(source: Source, episode: Episode, env: EnvConfig, render: RenderConfig,
             folder: Path) -> dict:
    """Everything a worker needs to render one clip (plain data: it crosses processes)."""
    sc = episode.scenario
    cid = clip_id(source, sc.key(), env, render)
    return {"id": cid, "path": str(Path(folder) / f"{cid}.mp4"), "method": source.method,
            "category": sc.category, "scenario_seed": sc.seed, "scenario_index": sc.index,
            "true_goal": sc.true_goal, "goals": sc.goals.tolist(), "qpos": episode.qpos.tolist(),
            "env": env.to_dict(), "render": render.identity()}


#: A clip set's drawn seed while its first render is under way (mode 0600, as the manifest
#: that replaces it): a render stopped before its manifest resumes on the same scenarios.
PENDING_SEED = ".pending-seed"


def clip_set_seed(folder: str | Path) -> int:
    """The seed to render the set in `folder` with when none is given: its manifest's, else
    the one a stopped render left, else a new 128-bit one (`study_seed`), noted in the
    folder until `build_clip_set` writes the manifest."""
    from training.scenarios import study_seed

    folder = Path(folder)
    previous = Manifest.read_if_present(folder)
    if previous is not None:
        return previous.clip_set.seed
    pending = folder / PENDING_SEED
    if pending.exists():
        return int(pending.read_text())
    seed = study_seed()
    folder.mkdir(parents=True, exist_ok=True)
    write_private(pending, str(seed))
    return seed


def build_clip_set(sources: list[Source], name: str, out: str | Path, per_category: int,
                   seed: int = 0, env: EnvConfig | None = None,
                   render: RenderConfig | None = None, workers: int = 1,
                   progress: Callable | None = None, keep: Collection[str] = ()) -> Manifest:
    """Select, render (resuming) and write the manifest of one clip set; returns it.

    A clip of an earlier selection that the new one lacks is deleted, unless its file is in
    `keep`: the files a study shows (app.services.studies.files_in_use), which a study's
    participants and its analysis still need, whatever the manifest now lists."""
    env = env or EnvConfig()
    render = render or RenderConfig()
    folder = Path(out) / name
    folder.mkdir(parents=True, exist_ok=True)
    previous = Manifest.read_if_present(folder)
    if previous is not None and _already_built(previous, sources, folder, per_category, seed,
                                               env, render):
        if previous.clip_set.name != name:  # the same clips copied under another name
            previous = previous.model_copy(update={
                "clip_set": previous.clip_set.model_copy(update={"name": name})})
            previous.write(folder)
        _pad(folder, previous.clips)  # a set rendered before its files were padded
        return previous
    old = {c.id: c for c in previous.clips} if previous else {}

    jobs, kept, skipped = [], [], []
    for source in sources:
        episodes, skips = select(source, env, seed, per_category)
        skipped += skips
        for ep in episodes:
            sc = ep.scenario
            cid = clip_id(source, sc.key(), env, render)
            if cid in old and (folder / old[cid].file).exists():
                kept.append(old[cid])
                continue
            job = make_job(source, ep, env, render, folder)
            if Path(job["path"]).exists():  # encoded before an interrupted run stopped
                kept.append(rendered_clip(job))
                continue
            jobs.append(job)
    records = list(kept)
    if jobs:
        _render_all(jobs, records, workers, progress(total=len(jobs), desc=f"rendering {name}",
                                                     unit="clip") if progress else None)

    manifest = _manifest(sources, name, records, skipped, per_category, seed, env, render)
    manifest.write(folder)
    (folder / PENDING_SEED).unlink(missing_ok=True)
    live = {c.file for c in records}
    for stale in folder.glob("*.mp4"):  # clips of an earlier selection that no longer belong
        if stale.name not in live and stale.name not in keep:
            stale.unlink()
    _pad(folder, records)
    return manifest


def _pad(folder: Path, clips: list[Clip]) -> None:
    """Every video of the set padded to one size: a size would name the clip (and its goal)
    to anyone who has seen the set's files (training.video.pad_alike)."""
    from training.video import pad_alike

    pad_alike([folder / c.file for c in clips if c.file])


def _render_all(jobs: list[dict], records: list[Clip], workers: int, bar) -> None:
    """Render `jobs`, appending each record as its clip is done. On Ctrl-C it stops at
    once: the clips not begun are never handed to a worker, those being encoded are
    abandoned (their workers ended, their partial files removed) and every finished clip
    is kept, so a rerun renders only what is missing."""
    try:
        if workers <= 1:
            from training.video import select_gl_backend

            select_gl_backend()
            for job in jobs:
                records.append(render_clip(job))
                if bar is not None:
                    bar.update(1)
            return
        ctx = multiprocessing.get_context("spawn")
        with futures.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(methods.extras(),)) as pool:
            # One clip per worker in flight: the executor starts whatever it holds even
            # after a cancel (a queue of workers + 1 more), so submitting every job at once
            # let five clips finish after a Ctrl-C on two workers.
            waiting = iter(jobs)
            running = {pool.submit(render_clip, j) for j in itertools.islice(waiting, workers)}
            try:
                while running:
                    finished, running = futures.wait(running, return_when=futures.FIRST_COMPLETED)
                    for done in finished:
                        records.append(done.result())
                        if bar is not None:
                            bar.update(1)
                    running |= {pool.submit(render_clip, j)
                                for j in itertools.islice(waiting, len(finished))}
            except KeyboardInterrupt:
                # The workers ignore the signal (a terminal sends it to the whole group):
                # ended here, they are this process's only children while it renders.
                for child in multiprocessing.active_children():
                    child.terminate()
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    except KeyboardInterrupt:
        for job in jobs:  # nothing half-encoded is left behind
            partial_path(job).unlink(missing_ok=True)
        raise
    finally:
        if bar is not None:
            bar.close()


def _already_built(previous: Manifest, sources: list[Source], folder: Path, per_category: int,
                   seed: int, env: EnvConfig, render: RenderConfig) -> bool:
    """Whether `previous` is exactly what this call would build, every clip on disk. The
    selection is deterministic in (sources, seed, per_category, env), and a clip id hashes
    its source's identity, scenario, env and render settings, so a manifest whose every id
    recomputes and whose every (method, category) holds `per_category` clips needs no
    episode recorded again (a rerun of `legible demo` takes seconds, not minutes)."""
    by_method = {s.method: s for s in sources}
    meta = previous.clip_set
    if (meta.methods != list(by_method) or meta.seed != seed or meta.per_category != per_category
            or meta.env_config_hash != env.config_hash()):
        return False
    counts: dict[tuple[str, str], int] = {}
    for c in previous.clips:
        source = by_method.get(c.method)
        key = f"{c.scenario_seed}/{c.category}/{c.scenario_index}"
        if (source is None or c.scenario_seed != seed or not (folder / c.file).exists()
                or clip_id(source, key, env, render) != c.id):
            return False
        counts[c.method, c.category] = counts.get((c.method, c.category), 0) + 1
    return counts == {(m, cat): per_category for m in by_method for cat in CATEGORIES}


def _manifest(sources: list[Source], name: str, records: list[Clip], skipped: list[Skipped],
              per_category: int, seed: int, env: EnvConfig, render: RenderConfig) -> Manifest:
    """The manifest of a clip set (rendered or tracks only), its clips in a stable order."""
    order = {s.method: k for k, s in enumerate(sources)}
    records = sorted(records, key=lambda c: (order.get(c.method, 99),
                                             CATEGORIES.index(c.category), c.scenario_index))
    return Manifest(
        clip_set=ClipSet(name=name, created=dt.datetime.now(dt.UTC).isoformat(),
                         fps=render.fps, width=render.width, height=render.height,
                         camera=scene_camera(env, render), env_config_hash=env.config_hash(),
                         hold_start_s=render.hold_start_s, hold_end_s=render.hold_end_s,
                         seed=seed, per_category=per_category,
                         methods=[s.method for s in sources]),
        clips=records, skipped=skipped)


def build_track_set(sources: list[Source], out_file: str | Path, per_category: int,
                    seed: int, env: EnvConfig | None = None,
                    render: RenderConfig | None = None) -> Manifest:
    """The study test set exactly as `build_clip_set` selects it (the same scenarios, clip
    ids and per-frame records), written as one tracks-only manifest file: every frame's
    tool tip, goals and times, no video (each clip's `file` is empty). Legibility can be
    measured from it at the cost of the simulation alone (`legible evaluate --tracks`)."""
    env = env or EnvConfig()
    render = render or RenderConfig()
    records, skipped = [], []
    for source in sources:
        episodes, skips = select(source, env, seed, per_category)
        skipped += skips
        records += [track_clip(make_job(source, ep, env, render, Path("."))) for ep in episodes]
    manifest = _manifest(sources, Path(out_file).stem, records, skipped, per_category, seed,
                         env, render)
    Path(out_file).parent.mkdir(parents=True, exist_ok=True)
    manifest.write_file(out_file)
    return manifest
