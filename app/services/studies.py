"""Creating a study from its definition (TOML or the dashboard's form) and the clip sets'
manifests, and editing a draft."""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Participant, Study, StudyClip
from app.services.withdrawal import withdraw
from app.statuses import StudyStatus
from contracts.manifest import Manifest, ManifestError
from contracts.names import PRACTICE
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


def files_in_use(session: Session, clip_set: str) -> set[str]:
    """The video files of `clip_set` that a study shows, whatever its status (a closed
    study's exports and analysis read them too): a re-render of the set must keep them."""
    return set(session.scalars(select(StudyClip.file).where(StudyClip.clip_set == clip_set)))


def clip_path(clips_dir: Path, clip: StudyClip) -> Path:
    """Where a study clip's video lies under the clips folder."""
    return clips_dir / clip.clip_set / clip.file


def missing_files(study: Study, clips_dir: Path) -> list[str]:
    """The study's clip files that are not on disk, as `SET/FILE`: a participant would be
    shown a video that cannot load."""
    return sorted(f"{c.clip_set}/{c.file}" for c in study.clips
                  if not clip_path(clips_dir, c).is_file())


def named_files(files: list[str], shown: int = 5) -> str:
    """A list of missing files for a message: the first `shown`, then how many more."""
    more = len(files) - shown
    return ", ".join(files[:shown]) + (f" and {more} more" if more > 0 else "")


def studies_missing_files(session: Session, clips_dir: Path) -> dict[Study, list[str]]:
    """Every study that is not closed and has clip files missing, with those files: what
    `legible serve` checks before it lets anyone in."""
    studies = session.scalars(select(Study).where(Study.status != StudyStatus.CLOSED))
    found = {study: missing_files(study, clips_dir) for study in studies}
    return {study: files for study, files in found.items() if files}


def find_study(session: Session, name: str) -> Study | None:
    """The study called `name`, if there is one: the one look-up by name (the pages' 404,
    the commands' error listing the studies)."""
    return session.scalar(select(Study).where(Study.name == name))


def create_study(session: Session, config: StudyConfig, clips_dir: Path,
                 status: StudyStatus = StudyStatus.OPEN) -> Study:
    """A study and its clips, checked to be runnable (the CLI opens it at once; the
    dashboard creates a draft, to be edited and piloted first)."""
    if find_study(session, config.name) is not None:
        raise StudyError(f"a study named {config.name!r} exists already")
    study = Study(name=config.name, title=config.title, status=status,
                  config=config.model_dump(mode="json"))
    session.add(study)
    _add_clips(study, config, clips_dir)
    session.flush()
    return study


def update_draft(session: Session, study: Study, config: StudyConfig, clips_dir: Path) -> int:
    """A draft's new definition, its clips read again; returns how many pilot sessions were
    discarded (they ran the old definition; a draft has served nobody else)."""
    if study.status != StudyStatus.DRAFT:
        raise StudyError(f"{study.name!r} is {study.status}: only a draft can be edited")
    if config.name != study.name:
        raise StudyError("a study's name cannot change (it is in its participant link)")
    people = session.scalars(select(Participant).where(Participant.study_id == study.id)).all()
    if any(not p.pilot for p in people):
        raise StudyError(f"{sum(not p.pilot for p in people)} participant(s) have started: "
                         "the definition is final")
    for pilot in people:
        withdraw(session, pilot)
    for clip in list(study.clips):
        session.delete(clip)
    study.clips.clear()
    session.flush()
    study.title, study.config = config.title, config.model_dump(mode="json")
    _add_clips(study, config, clips_dir)
    session.flush()
    return len(people)


def _add_clips(study: Study, config: StudyConfig, clips_dir: Path) -> None:
    counts: dict[tuple[str, str], int] = {}
    sets = [(s, False) for s in config.clip_sets]
    if config.practice_set:
        sets.append((config.practice_set, True))
    new: list[StudyClip] = []
    for clip_set, practice in sets:
        manifest = _manifest(clips_dir, clip_set)
        for clip in manifest.clips:
            if not practice and clip.method == PRACTICE:
                raise StudyError(f"clip set {clip_set!r} holds practice clips: choose it as "
                                 "the practice set, not as a study set")
            if not practice and clip.method not in config.labels:
                continue
            if not (clips_dir / clip_set / clip.file).is_file():
                raise StudyError(f"clip set {clip_set!r}: {clip.file} is missing")
            new.append(StudyClip(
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
    def plannable(per_category: int) -> str | None:
        """Why a session of every block cannot be made with `per_category` (None: it can)."""
        for method in config.labels:
            for category in config.categories:
                have = counts.get((method, category), 0)
                if have < per_category:
                    return f"method {method!r} has {have} {category} clips"
        try:  # every block in one session, no scene shown twice
            plan_blocks(clips_by_method(new), config.methods, per_category, config.categories,
                        {}, np.random.default_rng(0))
        except ValueError as exc:
            return str(exc)
        return None

    problem = plannable(config.clips_per_category)
    if problem is not None:
        fits = next((k for k in range(config.clips_per_category - 1, 0, -1)
                     if plannable(k) is None), None)
        advice = (f"with these clip sets, clips_per_category = {fits} works" if fits else
                  "these clip sets cannot fill a session even at one clip per category")
        raise StudyError(f"{problem}; each block needs {config.clips_per_category} per "
                         f"category: {advice}")
    practice_have = sum(1 for c in new if c.practice)
    if practice_have < config.practice_clips:
        raise StudyError(f"{config.practice_clips} practice clips wanted, {practice_have} found "
                         "(set practice_set)")
    study.clips.extend(new)


def clip_set_methods(clips_dir: Path) -> dict[str, list[str]]:
    """Every clip set under the clips folder and the methods it holds (the dashboard's
    choice of sets, and the methods whose labels it draws)."""
    from contracts.manifest import manifests_under

    return {folder.name: sorted({c.method for c in m.clips})
            for folder, m in manifests_under(clips_dir)}


def study_sets(methods_of: dict[str, list[str]]) -> dict[str, list[str]]:
    """The clip sets a study can show as its methods: all but the practice sets."""
    return {name: methods for name, methods in methods_of.items() if methods != [PRACTICE]}


def definition_from_form(fields: dict[str, str], methods_of: dict[str, list[str]]) -> dict:
    """The dashboard form as a study definition (what StudyConfig then validates, as it
    validates a TOML file): blank fields take their defaults, ticked sets are the clip
    sets, and without labels each method of the chosen sets gets a random one."""
    if fields.get("toml", "").strip():
        try:
            return tomllib.loads(fields["toml"])
        except tomllib.TOMLDecodeError as exc:
            raise StudyError(f"the TOML text does not parse: {exc}") from exc
    out: dict = {k: v.strip() for k, v in fields.items()
                 if k in FORM_FIELDS and v.strip() != ""}
    out["clip_sets"] = [name for name in methods_of if fields.get(f"clip_set:{name}") == "on"]
    labels = {}
    for line in fields.get("labels", "").splitlines():
        if line.strip():
            method, sep, label = line.partition("=")
            if not sep:
                raise StudyError(f"labels: write each as method = label ({line.strip()!r})")
            labels[method.strip()] = label.strip()
    if labels:
        out["labels"] = labels
    else:
        practice = out.get("practice_set")
        out["methods"] = sorted({m for s in out["clip_sets"] if s != practice
                                 for m in methods_of[s]})
    return out


#: The dashboard form's plain fields (StudyConfig's names; clip sets and labels apart).
FORM_FIELDS = ("name", "title", "language", "practice_set", "practice_clips", "clips_per_category",
               "consent_text", "duration_minutes", "contact", "withdrawal_text",
               "completion_code", "redirect_url", "no_consent_code", "no_consent_redirect_url",
               "min_video_px", "require_fine_pointer", "screened_out_code",
               "screened_out_redirect_url", "attention_rule", "failed_attention_code",
               "failed_attention_redirect_url", "target_participants", "dropout_minutes",
               "min_stroke_px", "fast_completion")


def definition_toml(config: StudyConfig) -> str:
    """The definition as `legible study create` reads it (None fields left out)."""
    import tomli_w

    return tomli_w.dumps({k: v for k, v in config.model_dump(mode="json").items()
                          if v is not None})
