"""The study protocol (paper §IV-A, IV-C; docs/architecture.md), without web code.

- `StudyConfig`: a study as its TOML file defines it (clip sets, blinded labels, clips per
  category per block, practice, consent text, Likert items, completion, target size).
- `balanced_latin_square`: method orders that counterbalance position and carry-over.
- `resolve_guess`: which goal a drawn stroke names (the one it encloses, else the one
  nearest its centroid); the browser highlights with the same rule, the server decides.
- `plan_blocks`: a participant's clips per block, no scene twice, least-shown first, shuffled.
"""

from __future__ import annotations

import secrets
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, field_validator, model_validator

from contracts.exports import SUBJECTIVE
from contracts.languages import N_, languages
from contracts.names import CATEGORIES

#: The header in which `legible simulate`'s bots send the study's simulation token (the
#: server's app/routes/api.py reads it; app/services/participants.py derives the token).
SIMULATION_HEADER = "X-Legible-Simulation"

#: Table I, the default questionnaire: each item with the Table II scale it measures.
TABLE_I: tuple[tuple[str, str], ...] = (
    (N_("The robot motion clearly conveys its target to me."), "legibility"),
    (N_("It was easy to predict which goal the robot wants to reach."), "legibility"),
    (N_("I can learn to well predict the robot's motion after several trials."), "learnability"),
    (N_("It was easier to guess the target of robot after several tests."), "learnability"),
    (N_("The robot's motion looked natural to me."), "naturalness"),
    (N_("The robot moved in a human-like way."), "naturalness"),
)

DEFAULT_CONSENT = N_(
    "You will watch short videos of a robot arm reaching for one of several green balls and "
    "draw, as early as you can, a circle around the ball you think it is reaching for. After "
    "each group of videos you answer a few short questions. Taking part is voluntary; you may "
    "stop at any time. We store your answers and drawings without your name."
)


DEFAULT_WITHDRAWAL = N_(
    "You may stop at any time without giving a reason. To have your answers deleted "
    "afterwards, write to the researcher with the personal code the last page gives you."
)

#: What a session takes besides watching (the estimate of `estimated_minutes`, announced
#: until the study has sessions of its own to measure): consent, demographics and
#: instructions; per clip, drawing and pressing Next; per questionnaire of six items.
SETUP_S, PER_CLIP_S, PER_LIKERT_S = 90.0, 4.0, 30.0
#: Completed sessions a study needs before its welcome page announces their median
#: duration instead of the estimate.
MEASURED_SESSIONS = 5


def estimated_minutes(clips: int, blocks: int, mean_clip_s: float) -> int:
    """Minutes a session takes, rounded up: `clips` videos of `mean_clip_s` seconds
    (practice included), `blocks` questionnaires and the pages around them."""
    seconds = SETUP_S + clips * (mean_clip_s + PER_CLIP_S) + blocks * PER_LIKERT_S
    return int(-(-seconds // 60))


class AttentionCheck(BaseModel):
    """An instructed-response item (Prolific's rule for attention checks: an explicit
    instruction, not a trick): a row of one block's questionnaire that tells the
    participant which answer to give."""

    #: The row's text, e.g. "To show that you read this, please choose 1 here."
    text: str = Field(min_length=10, max_length=500)
    #: The point (1..likert_points) the text asks for.
    answer: int = Field(ge=1)
    #: The block (1-based) whose questionnaire holds it.
    block: int = Field(1, ge=1)


class StudyConfig(BaseModel):
    """A study definition (`legible study create study.toml`)."""

    name: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")
    title: str = N_("Robot motion study")
    #: The participant pages' language: "en" or a catalog's (contracts/languages.py). The
    #: texts given here (title, consent, items, labels) are shown as written, so a study in
    #: another language writes them in it; the defaults are translated.
    language: str = "en"
    clip_sets: list[str]  # clip-set folders (relative to the clips directory)
    practice_set: str | None = None
    practice_clips: int = Field(1, ge=0, le=5)
    #: method name in the manifests → the label participants see ("Robot A"). A definition
    #: may instead give `methods = [...]`: the labels are then drawn at random when the
    #: definition is read (and stored with the study), so "Robot A" is not the first method.
    labels: dict[str, str]
    clips_per_category: int = Field(5, ge=1, le=30)
    categories: list[str] = list(CATEGORIES)
    consent_text: str = DEFAULT_CONSENT
    #: The time the welcome page announces; None: the median of the study's completed
    #: sessions once it has MEASURED_SESSIONS of them (by people), before that estimated
    #: from the clips' running time (`estimated_minutes`).
    duration_minutes: float | None = Field(None, gt=0, le=600)
    #: Who participants can write to (shown on the welcome and end pages when given).
    contact: str | None = Field(None, max_length=300)
    withdrawal_text: str = DEFAULT_WITHDRAWAL
    #: The questionnaire after each block: its items (the paper's Table I by default), the
    #: Table II scale each item counts towards, and the points of the answer scale (1..N).
    likert_items: list[str] = [text for text, _ in TABLE_I]
    likert_scales: list[str] = [scale for _, scale in TABLE_I]
    likert_points: int = Field(5, ge=2, le=11)
    #: Attention checks in the questionnaires (none by default). A participant fails when
    #: `attention_rule` says so: "any" check answered otherwise than instructed, or "all" of
    #: them. One who fails is sent on with `failed_attention_code` (and its redirect) when
    #: one is given, is exported with the outcome "failed_attention", and is left out of
    #: the analysis (its report says how many, and by which rule).
    attention_checks: list[AttentionCheck] = []
    attention_rule: Literal["any", "all"] = "any"
    failed_attention_code: str | None = Field(None, max_length=100)
    failed_attention_redirect_url: str | None = None
    completion_code: str | None = None
    redirect_url: str | None = None
    #: What someone who declines consent is given, so a recruitment platform's submission
    #: does not hang (Prolific asks for a "no consent" code or a return): a code, and a link
    #: the page sends them on to.
    no_consent_code: str | None = Field(None, max_length=100)
    no_consent_redirect_url: str | None = None
    #: Device requirements, checked when someone agrees, before anything of theirs is
    #: stored: the width (CSS px) the clip page's layout gives the video in their window,
    #: and a fine pointer (mouse or pen, not touch). Unset: every device takes part.
    min_video_px: int | None = Field(None, ge=100, le=1920)
    require_fine_pointer: bool = False
    #: What someone whose device does not meet them is given (as for no consent), so the
    #: platform's submission does not hang.
    screened_out_code: str | None = Field(None, max_length=100)
    screened_out_redirect_url: str | None = None
    target_participants: int = Field(15, ge=1)
    recruitment_params: list[str] = ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]
    #: The recruitment parameter that identifies a returning participant.
    identity_param: str = "PROLIFIC_PID"
    #: Recruitment parameters without which consent is refused (a link that lacks them was
    #: not the platform's): with only an ID, which is no secret, anyone with the link could
    #: resume someone's session; Prolific's SESSION_ID differs per attempt. Empty: plain
    #: links work (a lab study, the demo).
    required_params: list[str] = []
    #: Parameters whose values are compared case-folded (Prolific's IDs are hexadecimal,
    #: case-insensitive). Every value is trimmed before it is stored or matched, so
    #: "VICTIM-1", " victim-1" and "victim-1 " are one participant.
    case_insensitive_params: list[str] = ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]
    #: The recruitment parameters that only a participant's own link carries (Prolific's
    #: SESSION_ID differs per attempt): a recruitment ID opens its earlier session in a new
    #: browser only where these match too. A bare ID (anyone may know it) gets what an
    #: unknown one gets, a session of its own, marked as a duplicate of the ID.
    secret_params: list[str] = ["SESSION_ID"]
    #: A participant's cookie opens their session for this long after they agreed (and
    #: never once the study is closed).
    session_hours: float = Field(24.0, gt=0, le=24 * 60)
    #: Reloads (or the back button) that cut a study clip off: the clip is shown again from
    #: the start, and its response is left out of the analysis ("replayed"); the reload
    #: after this many ends the session, with `interrupted_code` (and its redirect) where
    #: one is given and the outcome "interrupted".
    max_interruptions: int = Field(3, ge=0, le=100)
    interrupted_code: str | None = Field(None, max_length=100)
    interrupted_redirect_url: str | None = None
    #: A participant idle this long without finishing counts as dropped (slot reassigned).
    dropout_minutes: float = Field(60.0, gt=0)
    #: A stroke whose points span less than this (CSS pixels, the larger side of its
    #: bounding box) is a tap, not a guess: it is stored, but names no goal.
    min_stroke_px: float = Field(12.0, ge=0, le=200)
    #: A view completed sooner after its page was served than the clip runs: "refuse" (the
    #: participant is asked to watch it to the end) or "flag" (kept, marked `too_fast`).
    fast_completion: Literal["refuse", "flag"] = "refuse"
    #: The server's clock against the page's (app/services/flow.py `clock_check`): a
    #: stroke's video times must lie within this many seconds of the video's playing time by
    #: the server's clock (since the video began to play) when it arrives, and its
    #: video-time span must match its wall-clock span as closely. Otherwise the stroke is
    #: kept and flagged, and its view is exported with exclusion reason "backdated" and so
    #: left out of the analysis. What it must cover: the "playing" report's and the
    #: stroke's trips and a frame's time (tenths of a second each).
    clock_tolerance_s: float = Field(1.0, ge=0)
    #: How long after its first request a video may begin to play: the page reports when
    #: it does, and the server holds the report within this window, so a page cannot date
    #: its video's start later than that. A browser buffers some seconds of a clip before it
    #: plays (Chromium about 4 s of media: 2.4 s after the first request, with the server's
    #: 1.5 s lead, on the demo's clips).
    clock_startup_s: float = Field(4.0, ge=0, le=30)
    #: A calibrated observer (`legible calibrate`) the dashboard plans the study's size
    #: with, before and beside the data: `power_observer = "calibrated:FILE"` in the
    #: definition; the file's content is stored with the study (the server reads no file).
    power_observer: dict | None = None

    @field_validator("power_observer", mode="before")
    @classmethod
    def _read_observer(cls, value: Any) -> Any:
        """A `calibrated:FILE` (or shipped name) becomes the observer file's content, checked."""
        from study.config import CALIBRATED_PREFIX, CalibratedObserver, read_calibrated

        if isinstance(value, str):
            spec = value if value.startswith(CALIBRATED_PREFIX) else CALIBRATED_PREFIX + value
            value = read_calibrated(spec).to_json()
        if value is not None and CalibratedObserver.from_json(
                value, "power_observer").observer != "bayes":
            raise ValueError("power_observer: a calibrated seq2seq observer reads its "
                             "predictor's run, which the server does not; plan with a Bayes "
                             "one here, or with `legible power --observer calibrated:FILE`")
        return value

    @model_validator(mode="before")
    @classmethod
    def _draw_labels(cls, data: Any) -> Any:
        """`methods` without `labels`: each method gets a blinded label at random."""
        if not isinstance(data, dict) or "methods" not in data:
            return data
        if "labels" in data:
            raise ValueError("give either labels (method = label) or methods (labels drawn "
                             "at random), not both")
        methods = list(data["methods"])
        if not methods or len(set(methods)) != len(methods) or len(methods) > 26:
            raise ValueError("methods: 1-26 distinct method names")
        order = secrets.SystemRandom().sample(range(len(methods)), len(methods))
        rest = {k: v for k, v in data.items() if k != "methods"}
        return {**rest, "labels": {m: f"Robot {chr(65 + k)}" for m, k in zip(methods, order)}}

    @field_validator("language")
    @classmethod
    def _known_language(cls, value: str) -> str:
        if value not in languages():
            raise ValueError(f"no catalog for language {value!r}; known: {', '.join(languages())}")
        return value

    @field_validator("redirect_url", "no_consent_redirect_url", "screened_out_redirect_url",
                     "failed_attention_redirect_url", "interrupted_redirect_url")
    @classmethod
    def _web_address(cls, url: str | None) -> str | None:
        """Only http(s): the end pages send the browser there (a `javascript:` address
        would run in the study's pages)."""
        if url is not None and not url.lower().startswith(("https://", "http://")):
            raise ValueError("a redirect must be an http:// or https:// address")
        return url

    @model_validator(mode="after")
    def _likert_shape(self) -> StudyConfig:
        if not self.likert_items:
            raise ValueError("likert_items needs at least one item")
        if len(self.likert_scales) != len(self.likert_items):
            raise ValueError(f"likert_scales names the scale of each of the "
                             f"{len(self.likert_items)} likert_items; it has "
                             f"{len(self.likert_scales)}")
        unknown = sorted(set(self.likert_scales) - set(SUBJECTIVE))
        if unknown:
            raise ValueError(f"likert_scales: {', '.join(unknown)} is not a Table II scale "
                             f"({', '.join(SUBJECTIVE)})")
        for k, check in enumerate(self.attention_checks, start=1):
            if check.answer > self.likert_points:
                raise ValueError(f"attention check {k} asks for {check.answer}, beyond the "
                                 f"1-{self.likert_points} scale")
            if check.block > len(self.labels):
                raise ValueError(f"attention check {k} is in block {check.block}; the study "
                                 f"has {len(self.labels)} blocks")
        return self

    def device_shortfall(self, video_px: int | None, pointer: str | None) -> str | None:
        """Why a device does not meet the requirements ("video_size", "pointer"), or None.
        A device that did not report (no script ran) does not meet a requirement."""
        if self.min_video_px is not None and (video_px is None or video_px < self.min_video_px):
            return "video_size"
        if self.require_fine_pointer and pointer != "fine":
            return "pointer"
        return None

    @property
    def likert_count(self) -> int:
        """Likert items in a block's questionnaire (its attention checks not counted)."""
        return len(self.likert_items)

    def questionnaire(self, block: int) -> list[tuple[int, str]]:
        """The rows of block `block`'s questionnaire as (question number, text): the Likert
        items 1..N, and this block's attention checks (numbered N + k, k their place in
        `attention_checks`) in the middle of them, where a skimming eye lands."""
        rows = list(enumerate(self.likert_items, start=1))
        checks = [(self.likert_count + k, c.text)
                  for k, c in enumerate(self.attention_checks, start=1) if c.block == block]
        middle = (len(rows) + 1) // 2
        return rows[:middle] + checks + rows[middle:]

    def attention_check(self, question: int) -> AttentionCheck | None:
        """The attention check a question number stands for (None: a Likert item)."""
        k = question - self.likert_count
        return self.attention_checks[k - 1] if 1 <= k <= len(self.attention_checks) else None

    def fails_attention(self, answers: dict[int, int]) -> bool:
        """Whether a participant's answers to the attention checks (question → value, the
        checks answered so far) fail them by `attention_rule`."""
        wrong = [self.attention_check(q).answer != v  # type: ignore[union-attr]
                 for q, v in answers.items() if self.attention_check(q) is not None]
        if not wrong:
            return False
        return any(wrong) if self.attention_rule == "any" else (
            all(wrong) and len(wrong) == len(self.attention_checks))

    def likert_scale(self, question: int) -> str:
        """The scale question `question` (1-based) counts towards."""
        return self.likert_scales[question - 1]

    @model_validator(mode="after")
    def _labels_are_distinct(self) -> StudyConfig:
        if len(set(self.labels.values())) != len(self.labels):
            raise ValueError("each method needs its own label")
        if len(self.labels) < 1:
            raise ValueError("labels: name at least one method")
        unknown = set(self.required_params) - set(self.recruitment_params)
        if unknown:
            raise ValueError(f"required_params {sorted(unknown)} must be recruitment_params too")
        return self

    @property
    def methods(self) -> list[str]:
        return list(self.labels)

    def normalised_id(self, name: str, value: str) -> str:
        """A recruitment value as it is stored and matched: trimmed, and case-folded where
        the platform's IDs are case-insensitive (`case_insensitive_params`)."""
        value = value.strip()
        return value.casefold() if name in self.case_insensitive_params else value

    @property
    def clips_per_session(self) -> int:
        """Practice clips plus every block's clips."""
        return self.practice_clips + len(self.methods) * len(self.categories) * \
            self.clips_per_category

    @classmethod
    def from_toml(cls, path: str | Path) -> StudyConfig:
        with open(path, "rb") as f:
            return cls.model_validate(tomllib.load(f))


def balanced_latin_square(n: int) -> list[list[int]]:
    """Rows of method indices; each method appears once per position and (for even n)
    follows every other method once. For odd n the mirrored rows are added (2n rows)."""
    if n < 1:
        raise ValueError("need at least one method")
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(v + r) % n for v in first] for r in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def _inside(point: Sequence[float], polygon: np.ndarray) -> bool:
    """Even-odd rule point-in-polygon (the stroke is closed back to its first point)."""
    x, y = point
    xs, ys = polygon[:, 0], polygon[:, 1]
    x2, y2 = np.roll(xs, -1), np.roll(ys, -1)
    crossing = (ys > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = xs + (y - ys) * (x2 - xs) / (y2 - ys)
    return bool(np.count_nonzero(crossing & (x < at)) % 2 == 1)


def resolve_guess(points: Sequence[Sequence[float]], goals_px: Sequence[Sequence[float]]) -> int | None:
    """The goal a stroke names: the one it encloses (nearest the centroid if several), else
    the goal nearest its centroid. Points and goals in the same (video pixel) coordinates."""
    if len(points) == 0 or len(goals_px) == 0:
        return None
    pts = np.asarray(points, float)[:, :2]
    goals = np.asarray(goals_px, float)
    centroid = pts.mean(axis=0)
    dist = np.linalg.norm(goals - centroid, axis=1)
    if len(pts) >= 3:
        enclosed = [i for i, g in enumerate(goals) if _inside(g, pts)]
        if enclosed:
            return min(enclosed, key=lambda i: dist[i])
    return int(dist.argmin())


def plan_blocks(clips_by_method: Mapping[str, Sequence[Mapping]], order: Sequence[str],
                per_category: int, categories: Sequence[str], shown: Mapping[str, int],
                rng: np.random.Generator) -> list[list[str]]:
    """Clip ids per block (one block per method, in `order`), no scene twice in a session.

    Each clip is a mapping with its "id", "category" and "scenario" (the scene it shows; the
    methods' clips of one scene share it). Per block: `per_category` clips of each category,
    from scenes not yet used by an earlier block, the least-shown clip first (`shown` counts
    earlier participants' assignments of each clip, i.e. of each (scene, method) pair), ties
    broken at random; the block's clips are then shuffled. A participant who saw a scene
    once would remember where it went, so the next method's clip of it would measure memory.
    """
    used: set[str] = set()
    blocks = []
    for method in order:
        chosen = []
        for category in categories:
            pool = [c for c in clips_by_method[method]
                    if c["category"] == category and c["scenario"] not in used]
            if len(pool) < per_category:
                raise ValueError(
                    f"{method}: only {len(pool)} {category} clips of scenes not shown in an "
                    f"earlier block; {per_category} per block needed (a session of "
                    f"{len(order)} blocks needs {len(order) * per_category} scenes per category)")
            keys = rng.random(len(pool))
            ranked = sorted(range(len(pool)), key=lambda i: (shown.get(pool[i]["id"], 0), keys[i]))
            picked = [pool[i] for i in ranked[:per_category]]
            used.update(c["scenario"] for c in picked)
            chosen += [c["id"] for c in picked]
        rng.shuffle(chosen)
        blocks.append(chosen)
    return blocks
