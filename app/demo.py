"""`legible demo`: a small study on SQLite, ready to serve."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from app.db import session_factory, upgrade
from app.models import Study
from app.services.studies import create_study
from study.protocol import StudyConfig

DEMO = {
    "name": "demo", "title": "Legible robot motion (demo)", "clip_sets": ["demo"],
    "practice_set": "practice", "practice_clips": 1, "labels": {"scripted": "Robot A"},
    "clips_per_category": 2, "completion_code": "DEMO-1234", "target_participants": 5,
}


def prepare_demo(data_dir: str | Path, progress: bool = False) -> str:
    """Render the demo clips (once), migrate the database, create the study; returns the URL."""
    from training.clips import Source, build_clip_set
    from training.controllers import ScriptedController
    from training.video import select_gl_backend

    data = Path(data_dir)
    clips = data / "clips"
    select_gl_backend()
    source = Source("scripted", "controller:scripted", ScriptedController)
    bar = tqdm if progress else None
    build_clip_set([source], "demo", clips, per_category=2, seed=0, workers=2, progress=bar)
    build_clip_set([source], "practice", clips, per_category=1, seed=1000, workers=1, progress=bar)
    url = f"sqlite:///{(data / 'demo.db').resolve()}"
    upgrade(url)
    with session_factory(url)() as session:
        if session.query(Study).filter_by(name="demo").first() is None:
            create_study(session, StudyConfig.model_validate(DEMO), clips)
            session.commit()
    return url
