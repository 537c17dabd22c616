"""Simulated participants: bots that play whole sessions through the study's real HTTP API.

A bot does what a person's browser does (welcome → consent with a recruitment ID →
demographics → every step → end page): it fetches each clip's video from its opaque URL,
"watches" it with a machine observer, and draws a circle around the goal the observer names,
at the video times the observer chooses, then answers the Likert items. The server's
answers tell nothing about a clip before it has played, so a bot learns which clip a view
plays through a channel only a simulation has: it enrols with the study's simulation token
(which the server's key derives, app/services/participants.py), and with it asks the
server for the view's clip id. Its session is then marked simulated: a bot is faster than
the video, so its clock is taken as its own.

For piloting a study end to end, and as a load generator: bots run concurrently on one
asyncio loop; `realtime` makes each wait out the clip's running time as a person would.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import time
import uuid
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path

import httpx
import numpy as np

from contracts.manifest import manifests_under
from study.analysis.manifest import ClipTrack, track
from study.analysis.measures import Stroke, correct_time, time_ratio
from study.analysis.observers import guess_strokes, load_predictor
from study.analysis.person import CIRCLE_S, aimed_circle, person_guesses
from study.config import BotConfig
from study.protocol import SIMULATION_HEADER, resolve_guess


class _JsonScripts(HTMLParser):
    """The `<script type="application/json" id=...>` blocks of a page, by id."""

    def __init__(self) -> None:
        super().__init__()
        self.found: dict[str, str] = {}
        self._open: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        key = a.get("id")
        if tag == "script" and a.get("type") == "application/json" and key:
            self._open = key
            self.found[key] = ""

    def handle_data(self, data: str) -> None:
        if self._open is not None:
            self.found[self._open] += data

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._open = None


def page_json(html: str) -> dict[str, dict]:
    """A participant page's machine-readable data (templates/base.html): "page-data" (the
    page's kind and what a program needs of it) and, on a clip page, "view-data" (what the
    page's own script plays and draws on)."""
    parser = _JsonScripts()
    parser.feed(html)
    return {key: json.loads(text) for key, text in parser.found.items()}


def page_of(r: httpx.Response) -> dict:
    """The page data of a response ({"page": "error"} for a page without any)."""
    return page_json(r.text).get("page-data", {"page": "error"})


class SimulationError(RuntimeError):
    """A bot met a page it did not expect (the message names the page and the bot)."""


@dataclass
class BotResult:
    bot: str
    observer: str
    views: int
    strokes: int
    seconds: float
    finished: bool


@dataclass
class Seen:
    """What a bot took from one clip: its own accuracy and timing, scored against the
    clip's true goal (which a person learns too, from where the arm ends up)."""

    correct: bool
    time_ratio: float  # 1 when wrong
    straightness: float  # start–goal distance / tool path length


#: What a bot's answer on each Table II scale rests on (docs/study.md, "Simulated participants").
SCALE_BASIS = {"legibility": "clarity", "learnability": "clarity late",
               "naturalness": "straightness"}


def likert_answers(block: list[Seen], rng: np.random.Generator, scales: list[str],
                   points: int = 5) -> dict[str, int]:
    """A bot's answers to a block's questionnaire (one per item, by the item's scale, as
    the page data names them): a stated rule, the same for every method, from what the bot
    itself saw (docs/study.md, "Simulated participants").

    clarity = (accuracy + 1 − mean time ratio) / 2 over the block's clips; a legibility
    item = 1 + (points − 1) · clarity; a learnability item the same over the block's second
    half (how readable the motion became after several trials); a naturalness item
    1 + (points − 1) · mean straightness. Each answer then moves by −1, 0 or +1
    (probabilities ¼, ½, ¼: people differ) and is rounded into 1..points."""
    def clarity(seen: list[Seen]) -> float:
        if not seen:
            return 0.5
        accuracy = float(np.mean([s.correct for s in seen]))
        return (accuracy + 1 - float(np.mean([s.time_ratio for s in seen]))) / 2

    basis = {"clarity": clarity(block), "clarity late": clarity(block[len(block) // 2:]),
             "straightness": float(np.mean([s.straightness for s in block])) if block else 0.5}
    span = points - 1
    return {f"q{item}": int(np.clip(round(1 + span * basis[SCALE_BASIS[scale]]
                                          + rng.choice([-1, 0, 1], p=[.25, .5, .25])),
                                    1, points))
            for item, scale in enumerate(scales, start=1)}


class ClipLibrary:
    """Every clip under a clips folder, by its id: the server names the clip of a
    simulated participant's view (`GET /api/views/{key}/clip`)."""

    def __init__(self, root: Path):
        self.tracks: dict[str, ClipTrack] = {}
        for _folder, manifest in manifests_under(root):
            for clip in manifest.clips:
                self.tracks[clip.id] = track(clip)
        if not self.tracks:
            raise SimulationError(f"no clip sets under {root}")

    def identify(self, clip_id: str) -> ClipTrack:
        """The clip the server named."""
        if clip_id not in self.tracks:
            raise SimulationError(f"the server played clip {clip_id}, which is not in the "
                                  "clips folder")
        return self.tracks[clip_id]


@dataclass
class _Bot:
    """One simulated participant: its name, how it behaves, and its own random numbers."""

    name: str
    observer: str
    careless: bool
    leaves_at: float | None  # share of the session's clips after which it walks away
    rng: np.random.Generator


def make_bot(name: str, k: int, config: BotConfig) -> _Bot:
    rng = np.random.default_rng([config.seed, int(hashlib.sha256(name.encode()).hexdigest()[:8], 16)])
    careless = bool(rng.random() < config.careless)
    leaves = rng.random() < config.dropout
    leaves_at = float(rng.uniform(0.2, 0.9)) if leaves else None
    return _Bot(name, config.observers[k % len(config.observers)], careless, leaves_at, rng)


async def run_bot(client: httpx.AsyncClient, study: str, bot: _Bot, library: ClipLibrary,
                  config: BotConfig, predictor=None) -> BotResult:
    """A whole session; a bot whose recruitment ID the study knows resumes it (as a person
    coming back does), so a rerun of the same bots finishes what an interrupted run left."""
    began = time.perf_counter()
    name = bot.name
    # SESSION_ID: the bot's own secret (the study's secret_params), so that a rerun resumes
    # its session by its link, as a returning person's platform link does
    link = {"PROLIFIC_PID": name, "SESSION_ID": f"{name}-session"}
    r = await client.get(f"/s/{study}", params=link)
    if page_of(r)["page"] == "welcome":
        r = await client.post(f"/s/{study}/consent",
                              data={"decision": "agree", **link,
                                    "simulation": client.headers[SIMULATION_HEADER]})
        _expect(r, "demographics", name, "consent")
        r = await client.post(f"/s/{study}/demographics", data={
            "age_band": "25-34", "gender": "prefer not to say",
            "familiarity": str(int(bot.rng.integers(1, 6))), "prior_studies": "no"})
        r = await client.get(f"/s/{study}/step")
    elif r.status_code != 200 or page_of(r)["page"] not in ("clip", "replay", "likert", "end"):
        _expect(r, "welcome", name, "welcome")
    views = strokes = 0
    block: list[Seen] = []
    while (page := page_of(r))["page"] != "end":
        if page["page"] == "clip":
            if bot.leaves_at is not None and not page["practice"] and \
                    page["number"] >= max(2, math.ceil(bot.leaves_at * page["total"])):
                return BotResult(name, bot.observer, views, strokes,
                                 time.perf_counter() - began, finished=False)
            view = page_json(r.text)["view-data"]
            n, seen = await _watch(client, view, library, bot, config, predictor)
            strokes += n
            done = await client.post(f"/api/views/{view['key']}/complete")
            if done.status_code != 200:
                hint = ("; the study refuses views completed faster than their clip runs "
                        "(fast_completion = \"refuse\"): run the bots with --realtime, or "
                        "pilot on a study with fast_completion = \"flag\""
                        if "watch the video" in done.text else "")
                raise SimulationError(f"{name}: completing a view failed: {done.text}{hint}")
            views += 1
            if not page["practice"]:
                block.append(seen)
            r = await client.get(view["next"])
        elif page["page"] == "replay":  # a rerun resuming a view it had begun
            r = await client.post(f"/s/{study}/replay",
                                  data={"key": page["key"], "showing": page["showing"]})
        elif page["page"] == "likert":
            answers = likert_answers(block, bot.rng, page["scales"], page["points"])
            answers |= attention_answers(page.get("attention", []), bot, page["points"])
            r = await client.post(f"/s/{study}/likert", data={"key": page["key"], **answers})
            block = []
        else:
            raise SimulationError(f"{name}: unexpected page ({r.status_code}): {r.text[:200]}")
    return BotResult(name, bot.observer, views, strokes, time.perf_counter() - began,
                     finished=True)


def attention_answers(checks: list[dict], bot: _Bot, points: int) -> dict[str, int]:
    """The questionnaire's attention checks (their question and the answer their text asks
    for, from the page's data): a careful bot gives the instructed answer, a careless one
    any answer on the scale, as a person not reading would."""
    return {f"q{c['question']}": (int(bot.rng.integers(1, points + 1)) if bot.careless
                                  else int(c["instructed"])) for c in checks}


def _straightness(track: ClipTrack) -> float:
    moving = track.times <= track.duration_s
    path = float(track.path_length[moving][-1] - track.path_length[moving][0])
    span = float(np.linalg.norm(track.ee_world[moving][-1] - track.ee_world[moving][0]))
    return min(1.0, span / path) if path > 0 else 1.0


def _guesses(track: ClipTrack, bot: _Bot, config: BotConfig, predictor) -> list[dict]:
    """The observer's guesses in motion time (a careless bot: one random goal, any time)."""
    n_goals = len(track.goals_world)
    if bot.careless:
        at = float(bot.rng.uniform(0.0, track.duration_s))
        return [{"start_s": at, "end_s": at, "goal": int(bot.rng.integers(n_goals))}]
    guesses = guess_strokes(track, bot.observer, config.observer_config, predictor)
    return person_guesses(track, guesses, config.observer_config.reaction_delay_s,
                          config.person, bot.rng)


async def _watch(client, view: dict, library: ClipLibrary, bot: _Bot, config: BotConfig,
                 predictor) -> tuple[int, Seen]:
    """Fetch the video's head (as a player does: it starts the view's clock) and learn its
    clip, then draw the observer's guesses on it."""
    video = await client.get(view["video"], headers={"Range": "bytes=0-1023"})
    if video.status_code not in (200, 206):
        raise SimulationError(f"the video did not come ({video.status_code}): {video.text[:200]}")
    named = await client.get(f"/api/views/{view['key']}/clip")
    if named.status_code != 200:
        raise SimulationError(f"the server did not name the clip ({named.status_code}); is "
                              "the simulation token the study's?")
    track = library.identify(named.json()["clip"])
    guesses = _guesses(track, bot, config, predictor)
    clock = time.perf_counter()
    resolved: list[Stroke] = []
    for g in guesses:
        # video time (a guess's spread may put it before the motion, never before the video)
        t = max(g["end_s"] + track.motion_start_s, CIRCLE_S)
        if config.realtime:
            await asyncio.sleep(max(0.0, t - (time.perf_counter() - clock)))
        cx, cy = view["goals"][g["goal"]]
        points = aimed_circle(cx, cy, t, config.person, bot.rng)
        goal = resolve_guess([p[:2] for p in points], view["goals"])  # as the page does
        body = {"uuid": str(uuid.uuid4()), "display": [view["width"], view["height"]],
                "points": points, "client_goal": goal}
        for attempt in range(5):  # as the browser's outbox does: retry until acknowledged
            r = await client.post(f"/api/views/{view['key']}/strokes", json=body)
            if r.status_code < 500:
                break
            await asyncio.sleep(0.2 * 2 ** attempt)
        if r.status_code >= 300:
            raise SimulationError(f"a stroke was refused ({r.status_code}): {r.text[:200]}")
        resolved.append(Stroke(g["start_s"], g["end_s"], goal))
    t_c = correct_time(resolved, track.true_goal)
    seen = Seen(correct=t_c is not None,
                 time_ratio=1.0 if t_c is None else time_ratio(t_c, track.duration_s),
                 straightness=_straightness(track))
    return len(guesses), seen


def _expect(r: httpx.Response, kind: str, bot: str, page: str) -> None:
    """Refuse a response that is not the `kind` of page (page data) the bot expects."""
    if r.status_code != 200 or page_of(r)["page"] != kind:
        raise SimulationError(f"{bot}: the {page} page did not come ({r.status_code}); is the "
                              f"study open? {r.text[:200]}")


async def simulate(url: str, study: str, participants: int, clips: Path, config: BotConfig,
                   token: str, concurrency: int = 20, prefix: str = "bot",
                   progress=None) -> list[BotResult]:
    """Run `participants` bots against a live server; each has its own cookie jar. `token`:
    the study's simulation token (app/services/participants.py simulation_token)."""
    library = ClipLibrary(clips)
    predictor = (load_predictor(config.observer_config.predictor)
                 if "seq2seq" in config.observers else None)
    gate = asyncio.Semaphore(concurrency)

    async def one(k: int) -> BotResult:
        async with gate:
            async with httpx.AsyncClient(base_url=url, follow_redirects=True, timeout=60.0,
                                         headers={SIMULATION_HEADER: token}) as client:
                name = f"{prefix}-{k:04d}"
                result = await run_bot(client, study, make_bot(name, k, config), library,
                                       config, predictor)
            if progress is not None:
                progress.update(1)
            return result

    return await asyncio.gather(*(one(k) for k in range(participants)))
