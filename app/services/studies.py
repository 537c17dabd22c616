"""Creating a study from its TOML definition and the clip sets' manifests."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Study, StudyClip
from app.statuses import StudyStatus
from contracts.manifest import Manifest, ManifestError
from study.protocol import StudyConfig, plan_blocks


class StudyError(ValueError):
    """A study definition that cannot be run as written."""


def _manifest(clips_dir: Path, clip_set: str) -> Manifest:
    try:
        return Manifest.read(clips_dir / clip_set)
    except ManifestError as exc:
        raise StudyError(f"clip set {clip_set!r}: {exc}") from exc


def clips_by_method(clips: Iterable[StudyClip]) -> dict[str, list[dict]]:
    """The study's (non-practice) clips as `protocol.plan_blocks` takes them."""
    by_method: dict[str, list[dict]] = {}
    for c in clips:
        if not c.practice:
            by_method.setdefault(c.method, []).append(
                {"id": c.clip_id, "category": c.category, "scenario": c.scenario})
    return by_method


def create_study(session: Session, config: StudyConfig, clips_dir: Path) -> Study:
    if session.scalar(select(Study).where(Study.name == config.name)):
        raise StudyError(f"a study named {config.name!r} exists already")
    study = Study(name=config.name, title=config.title, status=StudyStatus.OPEN,
                  config=config.model_dump(mode="json"))
    session.add(study)
    counts: dict[tuple[str, str], int] = {}
    sets = [(s, False) for s in config.clip_sets]
    if config.practice_set:
        sets.append((config.practice_set, True))
    for clip_set, practice in sets:
        manifest = _manifest(clips_dir, clip_set)
        for clip in manifest.clips:
            if not practice and clip.method not in config.labels:
                continue
            if not (clips_dir / clip_set / clip.file).is_file():
                raise StudyError(f"clip set {clip_set!r}: {clip.file} is missing")
            study.clips.append(StudyClip(
                clip_id=clip.id, clip_set=clip_set, file=clip.file, method=clip.method,
                category=clip.category, true_goal=clip.true_goal,
                goals_px=[list(p) for p in clip.goals_px], width=manifest.clip_set.width,
                height=manifest.clip_set.height, motion_start_s=clip.motion_start_s,
                duration_s=clip.duration_s, practice=practice,
                scenario=f"{clip.scenario_seed}:{clip.category}:{clip.scenario_index}",
                video_s=clip.n_frames / manifest.clip_set.fps))
            if not practice:
                key = (clip.method, clip.category)
                counts[key] = counts.get(key, 0) + 1
    for method in config.labels:
        for category in config.categories:
            have = counts.get((method, category), 0)
            if have < config.clips_per_category:
                raise StudyError(f"method {method!r} has {have} {category} clips; each block "
                                 f"needs {config.clips_per_category}")
    try:  # a session of every block must be possible without showing a scene twice
        plan_blocks(clips_by_method(study.clips), config.methods, config.clips_per_category,
                    config.categories, {}, np.random.default_rng(0))
    except ValueError as exc:
        raise StudyError(str(exc)) from exc
    practice_have = sum(1 for c in study.clips if c.practice)
    if practice_have < config.practice_clips:
        raise StudyError(f"{config.practice_clips} practice clips wanted, {practice_have} found "
                         "(set practice_set)")
    session.flush()
    return study
