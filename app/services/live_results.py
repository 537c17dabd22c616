"""The dashboard's live results: the analysis of a study's data so far and its agreement
with the machine observers, each recomputed only when the data changed (`ResultsCache`),
and the power planner beside them.

Every statistic comes from the analysis module (study.analysis.report.analyse) on the same
tidy tables as the exports, never from arithmetic of its own.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import LikertAnswer, Participant, SessionItem, Stroke, Study
from app.services.exports import Exporter
from app.statuses import ItemStatus
from study.protocol import StudyConfig


def data_version(session: Session, study: Study) -> tuple:
    """What the study's results depend on, in one cheap query: it changes with every stored
    stroke, answer, finished view, enrolment and withdrawal (ids only grow)."""
    people = select(Participant.id).where(Participant.study_id == study.id)
    items = select(SessionItem.id).where(SessionItem.participant_id.in_(people))
    def scalar(q):
        return q.scalar_subquery()

    row = session.execute(select(
        scalar(select(func.count()).where(Participant.study_id == study.id)),
        scalar(select(func.max(Participant.id)).where(Participant.study_id == study.id)),
        scalar(select(func.count()).where(Stroke.item_id.in_(items))),
        scalar(select(func.max(Stroke.id)).where(Stroke.item_id.in_(items))),
        scalar(select(func.count()).where(LikertAnswer.item_id.in_(items))),
        scalar(select(func.count()).select_from(SessionItem).where(
            SessionItem.participant_id.in_(people),
            SessionItem.status.in_([ItemStatus.COMPLETED, ItemStatus.INTERRUPTED]))))).one()
    return tuple(row)


class ResultsCache:
    """The live results per study, recomputed only when its data changed (the results page
    and each of its box plots used to run a whole export and analysis each)."""

    def __init__(self, size: int = 8):
        self.size = size
        self._entries: dict[tuple[int, bool, str], tuple[tuple, object]] = {}
        #: how many of each kind ran (tests read it)
        self.computed: Counter[str] = Counter()

    def get(self, session: Session, study: Study, clips_dir: Path, include_pilot: bool = False,
            kind: str = "analysis"):
        """The `kind` of result: "analysis" (`live_results`) or "agreement"
        (`live_agreement`), each recomputed when the study's data changed."""
        version = data_version(session, study)
        key = (study.id, include_pilot, kind)
        hit = self._entries.get(key)
        if hit is not None and hit[0] == version:
            return hit[1]
        compute = live_agreement if kind == "agreement" else live_results
        result = compute(session, study, clips_dir, include_pilot)
        self.computed[kind] += 1
        self._entries.pop(key, None)
        if len(self._entries) >= self.size:
            self._entries.pop(next(iter(self._entries)))
        self._entries[key] = (version, result)
        return result

    def planned(self, config: StudyConfig, study: Study, clips_dir: Path):
        """`planned_power`, once per study: it reads only the definition and the clips."""
        key = (study.id, False, "planned")
        if key not in self._entries:
            self._entries[key] = ((), planned_power(config, study, clips_dir))
        return self._entries[key][1]


def live_results(session: Session, study: Study, clips_dir: Path, include_pilot: bool = False):
    """The analysis of everything stored so far, pilot sessions too if asked (None while
    there is nothing to analyse)."""
    from study.analysis.report import analyse

    exporter = Exporter(session, study, clips_dir, include_pilot)
    responses = exporter.frame("responses")
    if responses.empty or not responses["effective"].astype(bool).any():
        return None
    likert = exporter.frame("likert")
    return analyse(responses, likert if len(likert) else None)


#: The machine observers the results page compares people with (default settings), and a
#: study's own calibrated observer (`power_observer`) when it has one.
AGREEMENT_OBSERVERS = ("bayes", "nearest")


def _study_tracks(study: Study, clips_dir: Path) -> dict:
    from study.analysis.manifest import load_clips

    tracks: dict = {}
    for name in study.definition.clip_sets:
        tracks |= load_clips(clips_dir / name)
    return tracks


def live_agreement(session: Session, study: Study, clips_dir: Path,
                   include_pilot: bool = False) -> list | None:
    """People against the machine observers on the clips they watched (the
    agreement report of `legible analyze --agree-with`), None before any answered view."""
    import dataclasses

    from study.analysis.agreement import agreement
    from study.config import CalibratedObserver, ObserverConfig

    exporter = Exporter(session, study, clips_dir, include_pilot)
    responses, strokes = exporter.frame("responses"), exporter.frame("strokes")
    if responses.empty or strokes.empty:
        return None
    tracks = _study_tracks(study, clips_dir)
    try:
        found = [agreement(strokes, responses, tracks, o, ObserverConfig())
                 for o in AGREEMENT_OBSERVERS]
        own = study.definition.power_observer
        if own:
            model = CalibratedObserver.from_json(own)
            found.append(dataclasses.replace(
                agreement(strokes, responses, tracks, "bayes", model.observer_config()),
                observer="calibrated"))
    except ValueError:  # no answered view yet
        return None
    return found


def planned_power(config: StudyConfig, study: Study, clips_dir: Path):
    """With a calibrated `power_observer`: the participants the study needs for the planned
    power, from simulated people of that observer on the study's clips (normal
    approximation, the trajectory and time ratios), or None. What a researcher plans with
    before anyone takes part."""
    if not config.power_observer:
        return None
    from study.analysis import tidy
    from study.analysis.observers import observe_people
    from study.analysis.power import power_table
    from study.analysis.tables import observations
    from study.config import CalibratedObserver, PowerConfig

    per_method = config.clips_per_category * len(config.categories)
    tracks = {k: t for k, t in _study_tracks(study, clips_dir).items()
              if t.method in config.labels}
    strokes, views = observe_people(tracks.values(),
                                    CalibratedObserver.from_json(config.power_observer),
                                    clips_per_method=per_method)
    table = tidy.responses_from_strokes(strokes, tracks, views)
    obs = observations(table, None, "participant")
    obs = obs[obs.measure.isin(("trajectory_ratio", "time_ratio"))]
    methods = [m for m in config.labels if m in set(table.method)]
    return power_table(obs, methods, PowerConfig(simulations=0, clips_per_method=per_method))


def planned_more(planned, analysis):
    """The calibrated plan with "you need N more": its participants less those with
    responses so far (None without a plan)."""
    if planned is None:
        return None
    from study.analysis.power import more_needed

    people = 0 if analysis is None else int(analysis.responses["participant"].nunique())
    return more_needed(planned, people)


#: The measures whose power the results page shows (the paper's headline ones).
POWER_MEASURES = ("trajectory_ratio", "legibility")


def power_now(analysis, config: StudyConfig):
    """Participants still needed for the planned power (study/config.py) per headline
    measure and pair of methods, at the effect and the responses per participant seen so
    far (normal approximation: cheap enough for every page view; `legible power` also
    simulates)."""
    from study.analysis.power import more_needed, power_table
    from study.config import PowerConfig

    obs = analysis.observations[analysis.observations.measure.isin(POWER_MEASURES)]
    table = power_table(obs, analysis.methods, PowerConfig(
        simulations=0, clips_per_method=config.clips_per_category * len(config.categories)))
    return more_needed(table, int(analysis.responses["participant"].nunique()))
