"""Simulated participants: bots that play whole sessions through the study's real HTTP API.

A bot does what a person's browser does (welcome → consent with a recruitment ID →
demographics → every step → end page): it fetches each clip's video from its opaque URL,
"watches" it with a machine observer, and draws a circle around the goal the observer names,
at the video times the observer chooses, then answers the Likert items. The server reveals
nothing about a clip, so a bot recognises the video it was served by its content (a hash
against the clip folder it was given), as a person recognises what they see.

For piloting a study end to end, and as a load generator: bots run concurrently on one
asyncio loop; `realtime` makes each wait out the clip's running time as a person would.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import re
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from contracts.manifest import manifests_under
from study.manifest import ClipTrack, track
from study.observers import ObserverConfig, guess_strokes, load_predictor

VIEW_DATA = re.compile(r'<script type="application/json" id="view-data">(.*?)</script>', re.S)
LIKERT_KEY = re.compile(r'name="key" value="([^"]+)"')
END_MARK = 'id="end"'


class SimulationError(RuntimeError):
    """A bot met a page it did not expect (the message names the page and the bot)."""


@dataclass(frozen=True)
class BotConfig:
    observer: str = "bayes"
    observer_config: ObserverConfig = ObserverConfig()
    #: Probability that a guess is replaced by a random other goal (a distracted person).
    noise: float = 0.0
    realtime: bool = False
    seed: int = 0


@dataclass
class BotResult:
    bot: str
    views: int
    strokes: int
    seconds: float


#: Bytes of a video a bot recognises it by: its head, which the server serves at once (the
#: MP4 index, with every frame's size, and the first frame, which shows the scene), as a
#: person recognises the scene at the first frame. The server streams the rest no faster
#: than it plays (app/services/streaming.py), so a bot never holds more than a person.
HEAD_BYTES = 16_384


class ClipLibrary:
    """Every clip under a clips folder, found by the SHA-256 of its video file's head."""

    def __init__(self, root: Path):
        self.tracks: dict[str, ClipTrack] = {}
        self.by_hash: dict[str, str] = {}
        wholes: dict[str, str] = {}  # head digest → whole-file digest
        for folder, manifest in manifests_under(root):
            for clip in manifest.clips:
                self.tracks[clip.id] = track(clip)
                data = (folder / clip.file).read_bytes()
                digest = hashlib.sha256(data[:HEAD_BYTES]).hexdigest()
                whole = hashlib.sha256(data).hexdigest()
                if wholes.setdefault(digest, whole) != whole:
                    raise SimulationError(f"two videos under {root} begin alike ({clip.id})")
                self.by_hash[digest] = clip.id
        if not self.by_hash:
            raise SimulationError(f"no clip sets under {root}")

    def identify(self, head: bytes) -> ClipTrack:
        clip_id = self.by_hash.get(hashlib.sha256(head[:HEAD_BYTES]).hexdigest())
        if clip_id is None:
            raise SimulationError("the server played a video that is not in the clips folder")
        return self.tracks[clip_id]


def circle_points(cx: float, cy: float, t0: float, t1: float, r: float = 14.0, n: int = 16,
                  wall_ms: int | None = None) -> list[list[float]]:
    """A closed circle of n + 1 stroke points [x, y, video_time, wall_clock_ms]."""
    wall = int(time.time() * 1000) if wall_ms is None else wall_ms
    return [[cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n),
             t0 + (t1 - t0) * k / n, wall + k] for k in range(n + 1)]


async def run_bot(client: httpx.AsyncClient, study: str, name: str, library: ClipLibrary,
                  config: BotConfig, predictor=None) -> BotResult:
    rng = np.random.default_rng([config.seed, int(hashlib.sha256(name.encode()).hexdigest()[:8], 16)])
    began = time.perf_counter()
    r = await client.get(f"/s/{study}", params={"PROLIFIC_PID": name})
    _expect(r, "I agree", name, "welcome")
    r = await client.post(f"/s/{study}/consent", data={"decision": "agree", "PROLIFIC_PID": name})
    _expect(r, "About you", name, "consent")
    r = await client.post(f"/s/{study}/demographics", data={
        "age_band": "25-34", "gender": "prefer not to say",
        "familiarity": str(int(rng.integers(1, 6))), "prior_studies": "no"})
    r = await client.get(f"/s/{study}/step")
    views = strokes = 0
    while END_MARK not in r.text:
        match = VIEW_DATA.search(r.text)
        if match:
            view = json.loads(match.group(1))
            strokes += await _watch(client, view, library, config, rng, predictor)
            done = await client.post(f"/api/views/{view['key']}/complete")
            if done.status_code != 200:
                hint = ("; the study refuses views completed faster than their clip runs "
                        "(fast_completion = \"refuse\"): run the bots with --realtime, or "
                        "pilot on a study with fast_completion = \"flag\""
                        if "watch the video" in done.text else "")
                raise SimulationError(f"{name}: completing a view failed: {done.text}{hint}")
            views += 1
            r = await client.get(view["next"])
        elif (key := LIKERT_KEY.search(r.text)) is not None:
            answers = {f"q{i}": str(int(rng.integers(1, 6))) for i in range(1, 7)}
            r = await client.post(f"/s/{study}/likert", data={"key": key.group(1), **answers})
        else:
            raise SimulationError(f"{name}: unexpected page ({r.status_code}): {r.text[:200]}")
    return BotResult(name, views, strokes, time.perf_counter() - began)


async def _watch(client, view: dict, library: ClipLibrary, config: BotConfig,
                 rng: np.random.Generator, predictor) -> int:
    """Fetch and recognise the video, then draw the observer's guesses on it."""
    video = await client.get(view["video"], headers={"Range": f"bytes=0-{HEAD_BYTES - 1}"})
    if video.status_code not in (200, 206):
        raise SimulationError(f"the video did not come ({video.status_code}): {video.text[:200]}")
    track = library.identify(video.content)
    guesses = guess_strokes(track, config.observer, config.observer_config, predictor)
    if not guesses:  # never sure enough: like a person, guess once the motion is over
        at = track.duration_s + config.observer_config.reaction_delay_s
        last = track.ee_world[track.times <= track.duration_s][-1]
        goal = int(np.linalg.norm(track.goals_world - last, axis=1).argmin())
        guesses = [{"start_s": at, "end_s": at, "goal": goal}]
    n_goals = len(view["goals"])
    clock = time.perf_counter()
    for g in guesses:
        goal = g["goal"]
        if config.noise and rng.random() < config.noise:
            goal = int(rng.choice([k for k in range(n_goals) if k != goal]))
        t = g["end_s"] + track.motion_start_s  # video time
        if config.realtime:
            await asyncio.sleep(max(0.0, t - (time.perf_counter() - clock)))
        cx, cy = view["goals"][goal]
        body = {"uuid": str(uuid.uuid4()), "display": [view["width"], view["height"]],
                "points": circle_points(cx, cy, max(0.0, t - 0.3), t), "client_goal": goal}
        for attempt in range(5):  # as the browser's outbox does: retry until acknowledged
            r = await client.post(f"/api/views/{view['key']}/strokes", json=body)
            if r.status_code < 500:
                break
            await asyncio.sleep(0.2 * 2 ** attempt)
        if r.status_code >= 300:
            raise SimulationError(f"a stroke was refused ({r.status_code}): {r.text[:200]}")
    return len(guesses)


def _expect(r: httpx.Response, text: str, bot: str, page: str) -> None:
    if r.status_code != 200 or text not in r.text:
        raise SimulationError(f"{bot}: the {page} page did not come ({r.status_code}); is the "
                              f"study open? {r.text[:200]}")


async def simulate(url: str, study: str, participants: int, clips: Path, config: BotConfig,
                   concurrency: int = 20, prefix: str = "bot", progress=None) -> list[BotResult]:
    """Run `participants` bots against a live server; each has its own cookie jar."""
    library = ClipLibrary(clips)
    predictor = (load_predictor(config.observer_config.predictor)
                 if config.observer == "seq2seq" else None)
    gate = asyncio.Semaphore(concurrency)

    async def one(k: int) -> BotResult:
        async with gate:
            async with httpx.AsyncClient(base_url=url, follow_redirects=True,
                                         timeout=60.0) as client:
                result = await run_bot(client, study, f"{prefix}-{k:04d}", library, config,
                                       predictor)
            if progress is not None:
                progress.update(1)
            return result

    return await asyncio.gather(*(one(k) for k in range(participants)))
