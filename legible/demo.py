"""`legible demo`: a small study on SQLite, ready to serve, with an admin account.

It orchestrates training/ (rendering) and app/ (database, study), so it lives in the
command-line layer, the only one that may import both.

The clips come from the bundled policies (policies/<method>/, see docs/results.md, "The
bundled policies") of every default method that has one (contracts/methods.py); the methods
without one are named on the console, and with none at all the scripted controller stands
in. The admin
password is generated on the first run and kept in `<data>/admin_password` (mode 600), so
every later run can print it again.
"""

from __future__ import annotations

import secrets
from pathlib import Path

from sqlalchemy import select
from tqdm import tqdm

from app.db import session_factory, upgrade
from app.models import AdminUser, Study
from app.services.accounts import create_user, reset_password
from app.services.studies import create_study, files_in_use
from contracts import methods as registry
from contracts.names import PRACTICE
from legible.policies import BUNDLED, missing, policy_sources
from study.protocol import StudyConfig
from training.config import RenderConfig

ADMIN_USER = "admin"

#: Clips per category in each block of a demo session.
DEMO_CLIPS_PER_CATEGORY = 1

DEMO = {
    "name": "demo", "title": "Legible robot motion (demo)", "clip_sets": ["demo"],
    "practice_set": "practice", "practice_clips": 1,
    "clips_per_category": DEMO_CLIPS_PER_CATEGORY, "completion_code": "DEMO-1234", "target_participants": 5,
    # the pages tell participants to write to the researcher: a study names who that is
    "contact": "the person running this demo (a real study names its researcher here)",
}


def demo_sources(methods: tuple[str, ...] | None = None, warn=lambda text: None) -> list:
    """Every method's source (the default methods unless named): a trained one's bundled
    policy where it has one, a planner's own; the scripted controller when none is left.
    `warn` is told which methods are left out, and why."""
    from training.sources import scripted_source

    methods = methods or registry.default_methods()
    absent = missing(BUNDLED, methods)
    present = [m for m in methods if m not in absent]
    if absent:
        warn(f"no bundled policy for {', '.join(absent)} in {BUNDLED} (train one: "
             'docs/methods.md, "Learning"); ' + ("the demo shows the others" if present else
                                                  "the demo shows the scripted reach instead"))
    if not present:
        return [scripted_source()]
    return policy_sources(BUNDLED, tuple(present))


def scenes_per_category(methods: int) -> int:
    """Scenes to render per category: a session shows no scene twice, so each of its
    `methods` blocks needs its own `clips_per_category` scenes of every category."""
    return methods * DEMO_CLIPS_PER_CATEGORY


def demo_admin(url: str, data: Path) -> tuple[str, str]:
    """The demo's admin account and its password (generated once, kept in the data folder)."""
    secret = data / "admin_password"
    with session_factory(url)() as session:
        exists = session.scalar(select(AdminUser).where(AdminUser.username == ADMIN_USER)) \
            is not None
        if secret.exists() and exists:
            return ADMIN_USER, secret.read_text().strip()
        password = secrets.token_urlsafe(12)
        (reset_password if exists else create_user)(session, ADMIN_USER, password)
    secret.write_text(password)
    secret.chmod(0o600)
    return ADMIN_USER, password


class DemoError(RuntimeError):
    """A demo folder set up otherwise than asked."""


def prepare_demo(data_dir: str | Path, progress: bool = False, warn=lambda text: None,
                 methods: tuple[str, ...] | None = None, render: RenderConfig | None = None
                 ) -> tuple[str, tuple[str, str]]:
    """Render the demo clips (once), migrate the database, create the study and the admin;
    returns the database URL and the admin's (name, password). `methods`: the study's
    (default: the registry's default set); `render`: the clips' settings (default
    RenderConfig's). Call `training.video.select_gl_backend` first,
    before anything imports mujoco."""
    from training.clips import build_clip_set, build_practice_set

    data = Path(data_dir)
    clips = data / "clips"
    sources = demo_sources(methods, warn)
    methods = tuple(s.method for s in sources)  # blinded labels drawn at random, stored
    url = f"sqlite:///{(data / 'demo.db').resolve()}"
    in_use: dict[str, set[str]] = {"demo": set(), PRACTICE: set()}
    if (data / "demo.db").exists():
        upgrade(url)
        with session_factory(url)() as session:
            study = session.scalar(select(Study).where(Study.name == "demo"))
            if study is not None and tuple(study.definition.methods) != methods:
                raise DemoError(f"{data} holds a demo of {', '.join(study.definition.methods)};"
                                f" for {', '.join(methods)} give another --data")
            in_use = {name: files_in_use(session, name) for name in in_use}
    bar = tqdm if progress else None
    build_clip_set(sources, "demo", clips, per_category=scenes_per_category(len(sources)),
                   seed=0, render=render, workers=2, progress=bar, keep=in_use["demo"])
    build_practice_set(clips, seed=1000, render=render, progress=bar, keep=in_use[PRACTICE])
    upgrade(url)
    with session_factory(url)() as session:
        if session.scalar(select(Study).where(Study.name == "demo")) is None:
            create_study(session, StudyConfig.model_validate({**DEMO, "methods": list(methods)}),
                         clips)
            session.commit()
    return url, demo_admin(url, data)
