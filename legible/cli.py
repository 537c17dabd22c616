"""One command-line tool, `legible`, with a subcommand per job.

Subcommands import their modules lazily, so `legible --help` stays instant and a missing
optional part only affects its own command.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import NoReturn

import click

from contracts import methods as registry
from contracts.names import OBSERVERS

# Only dataclasses: cheap to import, and the defaults in --help come from the config itself.
from training.config import (
    BASES,
    TRAIN_FIELDS,
    CurriculumConfig,
    RenderConfig,
    TrainConfig,
    get_field,
    with_field,
)


def _choose_gl_backend() -> None:
    """Pick MuJoCo's off-screen backend before anything imports mujoco (it reads MUJOCO_GL
    at import), so a machine without one gets the install hint, not MuJoCo's error."""
    from training.video import RenderError, select_gl_backend

    try:
        select_gl_backend()
    except RenderError as exc:
        raise click.ClickException(str(exc)) from exc


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """Legible robot motion: train planners, render clips, run the human study, analyse it."""


def _interrupted(hint: str) -> NoReturn:
    """Ctrl-C in a long command: say what is kept and how to go on; exit 130 (SIGINT)."""
    click.echo(f"\nstopped; {hint}", err=True)
    sys.exit(130)


#: `legible train`'s options, each setting one TrainConfig field (a dotted path): the only
#: place that ties the command line to the config; --help shows the config's defaults.
TRAIN_OPTIONS: dict[str, tuple[str, object, str]] = {
    flag: (TRAIN_FIELDS[flag.replace("-", "_")], kind, text) for flag, kind, text in (
    ("reward", click.Choice(list(registry.trained_methods())),
     "Legibility reward of iterations 2+ (iteration 1 is always FastApp)."),
    ("omega", float, "Legibility weight ω (default: the paper's for the reward)."),
    ("iterations", int, "Iterations of Algorithm 1."),
    ("updates-per-iteration", int, "PPO updates per iteration."),
    ("envs", int, "Parallel environments."),
    ("seed", int, "Seed of everything random in the run."),
    ("learning-rate", float, "PPO's learning rate."),
    ("action-repeat", int, "Control steps each policy decision is held."),
    ("n-steps", int, "Decisions per environment per PPO update."),
    ("residual-scale", float,
     "Largest tool-tip offset (m) the policy may bend the base's reach by."),
    ("shield-lookahead", float,
     "Safety shield: seconds a bent command is checked ahead for contact (0: off)."),
)}


def _with_default(text: str, default) -> str:
    return text if default is None else f"{text}  [default: {default}]"


def _train_options(command):
    for flag, (path, kind, text) in reversed(TRAIN_OPTIONS.items()):
        command = click.option(f"--{flag}", path.replace(".", "__"), type=kind, default=None,
                               help=_with_default(text, get_field(TrainConfig(), path)))(command)
    return command


@main.command()
@_train_options
@click.option("--base", "base", type=click.Choice([*BASES, "none"]),
              help="Controller whose reach the policy bends; 'none': the policy alone (the "
                   f"paper's setting).  [default: {TrainConfig.base}]")
@click.option("--curriculum", "curriculum", is_flag=True, default=None,
              help="Arrival-radius curriculum (CurriculumConfig); what a run with --base none "
                   "needs to learn at all.")
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Run directory (runs/NAME).")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint "
                                             "(--iterations may extend it).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def train(out: str, resume: bool, quiet: bool, **options) -> None:
    """Train a planner with the joint actor-critic loop (Algorithm 1).

    Ctrl-C stops at once and keeps the last finished iteration's checkpoint; `--resume`
    continues exactly as if the run had not stopped.
    """
    from pathlib import Path

    from training.joint import RunError, read_config, start_run
    from training.joint import train as run_training

    out_dir = Path(out)
    given = {name.replace("__", "."): value for name, value in options.items()
             if value is not None}
    if "base" in given:  # "none" is a choice, not an absent option
        given["base"] = None if given["base"] == "none" else given["base"]
    if given.pop("curriculum", None):
        given["curriculum"] = CurriculumConfig()
    iterations = given.pop("iterations", None)
    try:
        if resume:
            stored = read_config(out_dir)
            clash = {k: v for k, v in given.items() if get_field(stored, k) != v}
            if clash:
                raise RunError(f"{out} was made with " + ", ".join(
                    f"{k}={get_field(stored, k)!r}" for k in clash) + "; drop those options to "
                    "resume it, or train a new run into another --out")
        else:
            config = TrainConfig()
            for path, value in {**given, **({"iterations": iterations} if iterations else {})
                                }.items():
                config = with_field(config, path, value)
            start_run(config, out_dir)
        last = run_training(out_dir, iterations=iterations, progress=not quiet)
    except (RunError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        _interrupted(f"the last finished iteration is saved. Continue with: "
                     f"legible train --resume --out {out}")
    click.echo(f"done: {last} (metrics: {out_dir / 'metrics.csv'}, plots: "
               f"{out_dir / 'training.png'})")


@main.command()
@click.argument("run", required=False)
@click.option("--controller", type=click.Choice(["scripted"]),
              help="Evaluate the scripted controller instead of a trained run.")
@click.option("--episodes", default=8000, show_default=True, help="Random scenarios to run.")
@click.option("--seed", default=0, show_default=True, help="Scenario seed.")
@click.option("--json", "as_json", is_flag=True, help="Print only the JSON line.")
@click.option("--compare", nargs=3, type=click.Path(exists=True, file_okay=False),
              help="Three runs (FastApp, EffDist, TrajDist) to draw on one scenario (Fig. 6).")
@click.option("--figure", type=click.Path(dir_okay=False), help="Where --compare draws.")
@click.option("--scenario", "scenario_key", default="0/different_side/0", show_default=True,
              help="SEED/CATEGORY/INDEX of the scenario that --compare draws.")
@click.option("--tracks", "tracks_file", type=click.Path(dir_okay=False),
              help="Instead: write the study test set (the first --per-category successes per "
                   "category of --set-seed, as `legible render` selects them) as a tracks-only "
                   "clip manifest (every frame's tool tip, goals and times; no video).")
@click.option("--per-category", default=30, show_default=True, help="With --tracks.")
@click.option("--set-seed", default=0, show_default=True,
              help="With --tracks: the clip set's scenario seed.")
def evaluate(run, controller, episodes, seed, as_json, compare, figure, scenario_key,
             tracks_file, per_category, set_seed) -> None:
    """Success, collision rate, duration and path length / start–goal distance of a run.

    The summary is printed as a table and as one JSON line, and saved as
    RUN/evaluation.json. With --compare, draws three runs' paths instead (the paper's Fig. 6);
    with --tracks, writes the study test set's motions without rendering them.
    """
    from pathlib import Path

    from training.joint import RunError

    try:
        if compare:
            _compare(compare, figure, scenario_key)
            return
        if bool(run) == bool(controller):
            raise click.UsageError("give a RUN directory or --controller scripted")
        if tracks_file:
            _tracks(run, tracks_file, per_category, set_seed)
            return
        from training.evaluate import evaluate as run_eval

        if controller:
            from training.config import EnvConfig
            from training.controllers import ScriptedController
            from training.recording import Controller

            agent: Controller = ScriptedController()
            config = EnvConfig()
        else:
            from training.policy import TrainedPolicy

            policy = TrainedPolicy(Path(run))
            agent, config = policy, policy.config
        summary, _ = run_eval(agent, config, episodes, seed, progress=not as_json)
    except RunError as exc:
        raise click.ClickException(str(exc)) from exc
    summary = {"run": run or f"controller:{controller}", "seed": seed, **summary}
    if run:
        (Path(run) / "evaluation.json").write_text(json.dumps(summary, indent=1))
    if not as_json:
        for key, value in summary.items():
            shown = f"{value:.4g}" if isinstance(value, float) else value
            click.echo(f"{key:<18} {shown}")
    click.echo(json.dumps(summary))


def _tracks(run: str | None, out: str, per_category: int, seed: int) -> None:
    """`legible evaluate --tracks`: one method's study test set as a tracks-only manifest,
    with the clip ids `legible render` would give the same source (its --run / --controller
    identity)."""
    from training.clips import SelectionError, build_track_set

    [source] = _sources(() if run else ("scripted",), (run,) if run else ())
    try:
        manifest = build_track_set([source], out, per_category, seed)
    except SelectionError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"{out}: {len(manifest.clips)} tracks of {source.method} "
               f"({len(manifest.skipped)} scenarios skipped)")


def _compare(runs: tuple[str, str, str], figure: str | None, scenario_key: str) -> None:
    from pathlib import Path

    from training.plots import plot_paths
    from training.policy import TrainedPolicy
    from training.recording import record
    from training.scenarios import scenario

    if not figure:
        raise click.UsageError("--compare needs --figure out.png")
    try:
        seed, category, index = scenario_key.split("/")
        agents = [TrainedPolicy(Path(r)) for r in runs]
        sc = scenario(int(seed), category, int(index), agents[0].config)
    except ValueError as exc:
        raise click.UsageError(f"--scenario: {exc}") from exc
    episodes = {a.method: record([sc], a, a.config)[0] for a in agents}
    plot_paths(episodes, Path(figure))
    click.echo(f"{figure}: " + ", ".join(f"{m} {e.outcome}" for m, e in episodes.items()))


@main.group()
def db() -> None:
    """Database schema (Alembic migrations)."""


@db.command("upgrade")
@click.option("--url", envvar="LEGIBLE_DATABASE_URL", default="sqlite:///./legible.db",
              show_default=True, help="Database URL (or LEGIBLE_DATABASE_URL).")
def db_upgrade(url: str) -> None:
    """Apply all migrations to the database (a SQLite file that is not there is created,
    saying so)."""
    from app.db import sqlite_file, upgrade

    path = sqlite_file(url)
    if path is not None and not path.exists():
        click.echo(f"no database at {path.resolve()}: creating it (give --url or "
                   "LEGIBLE_DATABASE_URL for another)")
    upgrade(url)
    click.echo(f"database at the latest schema: {url}")


@main.group(name="study")
def study_group() -> None:
    """Create and list studies."""


@study_group.command("create")
@click.argument("toml_file", type=click.Path(exists=True, dir_okay=False))
def study_create(toml_file: str) -> None:
    """Create a study from its TOML definition (see README, "Running a study")."""
    from pydantic import ValidationError

    from app.config import get_settings
    from app.db import NotMigrated, check_migrated, session_factory
    from app.services.studies import StudyError, create_study
    from study.protocol import StudyConfig

    settings = get_settings()
    try:
        config = StudyConfig.from_toml(toml_file)
        check_migrated(settings.database_url)
        with session_factory(settings.database_url)() as session:
            study = create_study(session, config, settings.clips_dir)
            session.commit()
            n = len(study.clips)
    except ValidationError as exc:
        raise click.ClickException(f"{toml_file}: {exc}") from exc
    except (StudyError, NotMigrated) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"study {config.name!r} created with {n} clips: /s/{config.name}")


DB_OPTION = click.option("--db", "db_url", envvar="LEGIBLE_DATABASE_URL",
                         help="Database URL (default: LEGIBLE_DATABASE_URL or sqlite:///./legible.db).")


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True)
@click.option("--workers", default=1, show_default=True, help="uvicorn worker processes.")
@DB_OPTION
def serve(host: str, port: int, workers: int, db_url: str | None) -> None:
    """Serve the study (settings from LEGIBLE_* environment variables)."""
    from app.config import get_settings
    from app.db import NotMigrated, check_migrated
    from app.serving import PortTaken, check_port
    from app.serving import serve as run_server

    if db_url:  # through the environment, which the app (app/asgi.py) and every worker read
        os.environ["LEGIBLE_DATABASE_URL"] = db_url
        get_settings.cache_clear()
    settings = get_settings()
    try:
        check_migrated(settings.database_url)
        check_port(host, port)
    except (NotMigrated, PortTaken) as exc:
        raise click.ClickException(str(exc)) from exc
    run_server(settings, host, port, workers)


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True)
@click.option("--data", "data_dir", default="demo-data", show_default=True,
              type=click.Path(file_okay=False), help="Where the demo keeps clips and its database.")
@click.option("--no-serve", is_flag=True, help="Set everything up, print the addresses, exit.")
def demo(host: str, port: int, data_dir: str, no_serve: bool) -> None:
    """The demo study on SQLite: renders a small clip set from the bundled policies (once),
    creates the study and an admin account, and serves it (Ctrl-C stops it)."""
    from app.serving import PortTaken, check_port

    if not no_serve:
        try:
            check_port(host, port)  # before minutes of rendering, and before printing links
        except PortTaken as exc:
            raise click.ClickException(str(exc)) from exc
    _choose_gl_backend()
    from legible.demo import prepare_demo

    url, (user, password) = prepare_demo(data_dir, progress=True,
                                         warn=lambda t: click.echo(f"note: {t}", err=True))
    click.echo(f"participant: http://{host}:{port}/s/demo")
    click.echo(f"admin:       http://{host}:{port}/admin  (user {user}, password {password})")
    if no_serve:
        return
    from app.config import get_settings
    from app.serving import serve as run_server

    os.environ.update(LEGIBLE_DATABASE_URL=url, LEGIBLE_CLIPS_DIR=os.path.join(data_dir, "clips"),
                      LEGIBLE_DATA_DIR=data_dir)
    run_server(get_settings(), host, port)


def _database_session(url: str | None):
    """A session on the configured (or given) database, refusing an un-migrated one."""
    from app.config import get_settings
    from app.db import NotMigrated, check_migrated, session_factory

    url = url or get_settings().database_url
    try:
        check_migrated(url)
    except NotMigrated as exc:
        raise click.ClickException(str(exc)) from exc
    return session_factory(url)()



@main.group()
def admin() -> None:
    """Admin accounts of the dashboard (/admin)."""


def _password(stdin: bool) -> str:
    if stdin:
        return sys.stdin.readline().rstrip("\n")
    return click.prompt("Password", hide_input=True, confirmation_prompt=True)


def _with_password(action: str, name: str, password_stdin: bool, db_url: str | None) -> None:
    from app.services import accounts

    with _database_session(db_url) as session:
        try:
            getattr(accounts, action)(session, name, _password(password_stdin))
        except accounts.AccountError as exc:
            raise click.ClickException(str(exc)) from exc


@admin.command("create-user")
@click.argument("name")
@click.option("--password-stdin", is_flag=True, help="Read the password from standard input.")
@DB_OPTION
def admin_create_user(name: str, password_stdin: bool, db_url: str | None) -> None:
    """Create an admin account (the password is prompted twice, or read from stdin)."""
    _with_password("create_user", name, password_stdin, db_url)
    click.echo(f"admin {name!r} created; log in at /admin")


@admin.command("reset-password")
@click.argument("name")
@click.option("--password-stdin", is_flag=True, help="Read the password from standard input.")
@DB_OPTION
def admin_reset_password(name: str, password_stdin: bool, db_url: str | None) -> None:
    """Set a new password (the user's open sessions end)."""
    _with_password("reset_password", name, password_stdin, db_url)
    click.echo(f"password of {name!r} changed")


@admin.command("unlock")
@click.argument("name")
@DB_OPTION
def admin_unlock(name: str, db_url: str | None) -> None:
    """Forget a user's failed logins, so that no wait holds their next login."""
    from app.services.accounts import unlock

    with _database_session(db_url) as session:
        n = unlock(session, name)
    click.echo(f"{n} failed login(s) of {name!r} forgotten")


@admin.command("list")
@DB_OPTION
def admin_list(db_url: str | None) -> None:
    """List the admin accounts."""
    from app.services.accounts import list_users

    with _database_session(db_url) as session:
        users = list_users(session)
    for user in users:
        click.echo(f"{user.username}\tcreated {user.created_at:%Y-%m-%d %H:%M}")
    if not users:
        click.echo("no admin accounts yet: legible admin create-user NAME")


@main.command()
@click.option("--study", "study_name", required=True, help="Study name.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--include-pilot", is_flag=True, help="Also export pilot (preview) sessions.")
@click.option("--clips", "clips_dir", type=click.Path(file_okay=False),
              help="Clips folder (default: LEGIBLE_CLIPS_DIR): the manifests give the measures.")
@DB_OPTION
def export(study_name: str, out: str, include_pilot: bool, clips_dir: str | None,
           db_url: str | None) -> None:
    """Write responses.csv, strokes.csv, likert.csv and codebook.json of a study."""
    from pathlib import Path

    from app.config import get_settings
    from app.services.exports import Exporter, find_study
    from study.manifest import ManifestError

    with _database_session(db_url) as session:
        try:
            study = find_study(session, study_name)
            exporter = Exporter(session, study, Path(clips_dir or get_settings().clips_dir),
                                include_pilot)
            paths = exporter.write(Path(out))
        except (LookupError, ManifestError) as exc:
            raise click.ClickException(str(exc)) from exc
    click.echo("wrote " + ", ".join(str(p) for p in paths.values()))


def _method_list(ctx, param, value: str) -> tuple[str, ...]:
    """--methods a,b: trained methods from the registry (contracts/methods.py), the
    reference among them."""
    names = tuple(dict.fromkeys(v.strip() for v in value.split(",") if v.strip()))
    known = registry.trained_methods()
    unknown = [n for n in names if n not in known]
    if unknown or registry.CONTROL not in names:
        raise click.BadParameter(
            (f"unknown: {', '.join(unknown)}; " if unknown else "")
            + f"the methods come from {', '.join(known)} and include {registry.CONTROL} "
              "(the reference)", param_hint="--methods")
    return names


def _methods_option(help_text: str):
    """The --methods option of the commands that compare methods; default: the registry's."""
    return click.option("--methods", default=",".join(
        m for m in registry.default_methods() if registry.get(m).trained), show_default=True,
        callback=_method_list, help=help_text)


def _observer_list(ctx, param, value: str) -> tuple[str, ...]:
    """--observer a,b: the observers named, each known."""
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    unknown = [n for n in names if n not in OBSERVERS]
    if unknown or not names:
        raise click.BadParameter(f"{', '.join(unknown) or 'nothing'}: the observers are "
                                 f"{', '.join(OBSERVERS)}", param_hint="--observer")
    return names


#: Where `analyze` and `power` take their responses from (exactly one source).
RESPONSE_SOURCES = [
    click.option("--responses", type=click.Path(dir_okay=False), help="responses.csv (tidy export)."),
    click.option("--strokes", type=click.Path(dir_okay=False),
                 help="strokes.csv: measures are recomputed with the manifests of --clips."),
    click.option("--views", type=click.Path(dir_okay=False),
                 help="Optional views table (participant, clip, view, block, view_status) for "
                      "--strokes."),
    click.option("--observer", type=click.Choice(OBSERVERS),
                 help="Let a machine observer watch every clip of --clips instead of people."),
    click.option("--clips", type=click.Path(file_okay=False),
                 help="A clip set (or a folder of sets)."),
    click.option("--likert", type=click.Path(dir_okay=False), help="likert.csv (tidy export)."),
    click.option("--db", "db_url", help="Read from the study database (with --study)."),
    click.option("--study", "study_name", help="Study name in the database."),
    click.option("--delay", default=0.3, show_default=True, help="Observer reaction delay (s)."),
    click.option("--beta", default=10.0, show_default=True,
                 help="Bayes observer rationality (1/m)."),
    click.option("--threshold", default=0.6, show_default=True, help="Bayes observer confidence."),
    click.option("--predictor", type=click.Path(exists=True),
                 help="seq2seq observer: a training run (its latest predictor) or a predictor.pt."),
]


LIKERT_UNIT = click.option(
    "--likert-unit", type=click.Choice(["participant", "item"]), default="participant",
    show_default=True, help="Likert observations: one score per participant and scale (the "
    "mean of its items), or every answer (the item convention).")


def _response_sources(command):
    for option in reversed(RESPONSE_SOURCES):
        command = option(command)
    return command


def _load_responses(responses, strokes, views, observer, clips, likert, db_url, study_name,
                    delay, beta, threshold, predictor):
    """(responses, likert or None) from the one source given (RESPONSE_SOURCES)."""
    from study import tidy
    from study.manifest import ManifestError, load_clips
    from study.observers import ObserverConfig, observe

    sources = [responses is not None, strokes is not None, observer is not None,
               db_url is not None]
    if sum(sources) != 1:
        raise click.UsageError("give exactly one of --responses, --strokes, --observer, --db")
    try:
        if db_url:
            if not study_name:
                raise click.UsageError("--db needs --study NAME")
            return _from_database(db_url, study_name, clips)
        if responses:
            table = tidy.read_responses(responses)
        else:
            if not clips:
                raise click.UsageError("--strokes and --observer need --clips DIR")
            tracks = load_clips(clips)
            if observer:
                cfg = ObserverConfig(reaction_delay_s=delay, beta=beta, threshold=threshold,
                                     predictor=predictor)
                stroke_table, view_table = observe(tracks.values(), observer, cfg)
            else:
                stroke_table = tidy.read_strokes(strokes)
                view_table = tidy.read_csv(views, ["participant", "clip", "view", "block",
                                                   "view_status"]) if views else None
            table = tidy.responses_from_strokes(stroke_table, tracks, view_table)
        return table, tidy.read_likert(likert) if likert else None
    except (tidy.TidyError, ManifestError, LookupError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc


@main.command()
@_response_sources
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--alpha", default=0.05, show_default=True, help="Significance level for H1/H2.")
@click.option("--title", default="Legibility study", show_default=True)
@LIKERT_UNIT
def analyze(out, alpha, title, likert_unit, **source) -> None:
    """Tables II-III, normality, per-category tables, plots and report (md, html, tex).

    Give exactly one source: --responses, --strokes with --clips, --observer with --clips,
    or --db with --study.
    """
    from study.report import analyse, write_report

    table, answers = _load_responses(**source)
    if table.empty:
        raise click.ClickException(
            "no responses to analyse. Pilot sessions are left out of exports by default: "
            "to analyse a pilot, export it with `legible export --include-pilot` (or the "
            "dashboard's ZIP with pilots) and analyse that")
    result = analyse(table, answers, alpha, likert_unit)
    files = write_report(result, out, title)
    click.echo(f"analysed {len(table)} responses of {', '.join(result.methods)}: "
               f"{int(table['effective'].astype(bool).sum())} effective")
    for h in result.hypotheses:
        click.echo(f"{h.name}: {h.verdict}")
    click.echo(f"wrote {len(files)} tables and reports to {out}")


@main.command()
@_response_sources
@click.option("--alpha", default=0.05, show_default=True, help="Two-sided level of the test.")
@click.option("--power", "target", default=0.8, show_default=True, help="Power wanted.")
@click.option("--simulations", default=200, show_default=True,
              help="Resampled studies per participant count tried.")
@click.option("--clips-per-method", default=15, show_default=True,
              help="Clips a participant sees per method (the protocol's 3 × 5), for responses "
                   "without participants (a machine observer).")
@click.option("--seed", default=0, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), help="Also write the table as CSV.")
@LIKERT_UNIT
def power(alpha, target, simulations, clips_per_method, seed, out, likert_unit, **source) -> None:
    """Participants a study needs: per measure and pair of methods, the effect size and
    the participants for the wanted power with the rank-sum test, by the normal
    approximation and by resampling participants (both shown).

    Takes its responses as `legible analyze` does: machine observers, a pilot's export,
    or the study's own database so far.
    """
    from study.power import PowerConfig, power_table, shown
    from study.tables import display_name, method_order, observations

    table, answers = _load_responses(**source)
    methods = method_order(table["method"].astype(str))
    try:
        config = PowerConfig(alpha, target, simulations, seed, clips_per_method)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc
    result = power_table(observations(table, answers, likert_unit), methods, config)
    if out:
        result.to_csv(out, index=False)
    people = table["participant"].nunique()
    click.echo(f"{people} participant(s) in the data"
               + (f" (read as pseudo-participants of {clips_per_method} responses per method)"
                  if people < 2 else "") + f"; for {target:.0%} power at α = {alpha}:")
    click.echo(f"{'measure':<18}{'pair':<22}{'d':>7}{'P(A>B)':>8}{'power now':>11}"
               f"{'normal':>9}{'simulated':>11}")
    for t in result.itertuples():
        pair = f"{display_name(t.method_a)}–{display_name(t.method_b)}"
        click.echo(f"{t.measure:<18}{pair:<22}{t.d:>7.2f}{t.p_superiority:>8.2f}"
                   f"{t.power_now:>11.2f}{shown(t.needed_normal):>9}"
                   f"{shown(t.needed_simulated):>11}")


@main.command()
@click.option("--url", required=True, help="The study server, e.g. http://127.0.0.1:8000.")
@click.option("--study", "study_name", required=True, help="Study name (its /s/NAME page).")
@click.option("--participants", default=10, show_default=True, help="Number of bots.")
@click.option("--clips", required=True, type=click.Path(exists=True, file_okay=False),
              help="The clips folder the server plays from (bots recognise videos in it).")
@click.option("--observer", "observers", default="bayes", show_default=True,
              callback=_observer_list,
              help="How a bot guesses: nearest, bayes or seq2seq; a comma-separated mix is "
                   "dealt out to the bots in turn.")
@click.option("--noise", default=0.0, show_default=True,
              help="Probability that a guess goes to a random other goal.")
@click.option("--motor-noise", default=0.0, show_default=True,
              help="SD (px) of a stroke's aim and of its points: a stroke may miss its ball.")
@click.option("--careless", default=0.0, show_default=True,
              help="Share of bots that guess a random goal at a random time on every clip.")
@click.option("--dropout", default=0.0, show_default=True,
              help="Share of bots that leave in the middle of a random block.")
@click.option("--delay", default=0.6, show_default=True, help="Reaction delay (s).")
@click.option("--predictor", type=click.Path(exists=True), help="seq2seq: a run or predictor.pt.")
@click.option("--realtime", is_flag=True, help="Wait out each clip as a person would.")
@click.option("--concurrency", default=20, show_default=True, help="Bots at the same time.")
@click.option("--seed", default=0, show_default=True)
@click.option("--prefix", default="bot", show_default=True,
              help="Recruitment IDs are PREFIX-0000, PREFIX-0001, ... (a rerun with the same "
                   "IDs resumes the bots' sessions).")
def simulate(url, study_name, participants, clips, observers, noise, motor_noise, careless,
             dropout, delay, predictor, realtime, concurrency, seed, prefix) -> None:
    """Simulated participants: bots that play whole sessions through the HTTP API.

    Each bot answers the Likert items by a stated rule from its own accuracy and timing on
    the block (README, "Simulated participants")."""
    import asyncio
    from pathlib import Path

    import httpx
    from tqdm import tqdm

    from study.observers import ObserverConfig
    from study.simulate import BotConfig, SimulationError
    from study.simulate import simulate as run

    try:
        config = BotConfig(observers, ObserverConfig(reaction_delay_s=delay, predictor=predictor),
                           noise, motor_noise, careless, dropout, realtime, seed)
        with tqdm(total=participants, unit="bot", desc="simulate") as bar:
            results = asyncio.run(run(url, study_name, participants, Path(clips), config,
                                      concurrency, prefix, bar))
    except (SimulationError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except httpx.HTTPError as exc:
        raise click.ClickException(f"cannot talk to {url}: {exc}") from exc
    views = sum(r.views for r in results)
    strokes = sum(r.strokes for r in results)
    click.echo(json.dumps({"participants": len(results), "views": views, "strokes": strokes,
                           "finished": sum(r.finished for r in results),
                           "mean_session_s": round(sum(r.seconds for r in results) / len(results), 2)}))


@main.command()
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Output folder: every stage's results, and report.md / report.html.")
@_methods_option("Methods to compare, comma-separated (FastApp is the reference).")
@click.option("--train", is_flag=True,
              help="Retrain the policies first: a sweep of --seeds seeds per method "
                   "(the bundled recipe, OUT/sweep/), each method's median seed in OUT/runs/.")
@click.option("--seeds", default=1, show_default=True,
              help="With --train: training seeds per method (1..K); the report gives the "
                   "spread across them.")
@click.option("--per-category", default=30, show_default=True,
              help="Study clips per category and method (the paper: 30).")
@click.option("--participants", default=15, show_default=True,
              help="Bots per observer (the paper: 15 people).")
@click.option("--observers", default="bayes,nearest,seq2seq", show_default=True,
              callback=_observer_list, help="Observers the bots play, one study each.")
@click.option("--episodes", default=8000, show_default=True,
              help="Random motions per method for the Section V figures (the paper: 8000).")
@click.option("--db", "db_url", help="Database URL, e.g. postgresql+psycopg://... (default: "
              "SQLite OUT/study.db; never LEGIBLE_DATABASE_URL, so a study's own database is "
              "not filled with bots).")
@click.option("--seed", type=int, help="Clip-set seed (default: drawn once and recorded).")
@click.option("--delay", default=0.6, show_default=True, help="Bots' reaction delay (s).")
@click.option("--noise", default=0.0, show_default=True, help="As `legible simulate --noise`.")
@click.option("--motor-noise", default=0.0, show_default=True,
              help="As `legible simulate --motor-noise`.")
@click.option("--careless", default=0.0, show_default=True, help="As `legible simulate --careless`.")
@click.option("--dropout", default=0.0, show_default=True, help="As `legible simulate --dropout`.")
@click.option("--power-simulations", default=200, show_default=True,
              help="Resampled studies per participant count in the power section.")
@click.option("--workers", default=max(1, (os.cpu_count() or 1)), show_default=True,
              help="Processes for evaluation and rendering.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
def reproduce(out, methods, train, seeds, per_category, participants, observers, episodes, db_url, seed,
              delay, noise, motor_noise, careless, dropout, power_simulations, workers,
              quiet) -> None:
    """The paper's Section V end to end: evaluate, render, run a bot study on the real
    server, analyse, and report our figures beside the paper's (OUT/report.html).

    Every stage resumes from what OUT holds: after Ctrl-C, run the same command again.
    """
    from pathlib import Path

    _choose_gl_backend()
    from legible.reproduce import ReproduceConfig, ReproduceError, Reproduction

    try:
        if seeds != 1 and not train:
            raise click.BadParameter("--seeds needs --train", param_hint="--seeds")
        config = ReproduceConfig(
            Path(out), train, methods, per_category=per_category, seeds=seeds,
            participants=participants, observers=observers, episodes=episodes, db_url=db_url,
            seed=seed, workers=workers, delay_s=delay, noise=noise, motor_noise_px=motor_noise,
            careless=careless, dropout=dropout, power_simulations=power_simulations,
            progress=not quiet)
        files = Reproduction(config).run_all()
    except (ReproduceError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        _interrupted(f"what is done is kept. Continue with the same command (legible "
                     f"reproduce --out {out} ...)")
    click.echo(f"report: {files['report.html']} ({files['report.md']}); "
               f"comparison: {files['comparison.csv']}")


def _from_database(db_url: str, study_name: str, clips: str | None):
    """(responses, likert) of a study, through the same mapping as `legible export`."""
    from pathlib import Path

    from app.config import get_settings
    from app.services.exports import Exporter, find_study

    with _database_session(db_url) as session:
        exporter = Exporter(session, find_study(session, study_name),
                            Path(clips or get_settings().clips_dir))
        responses, likert = exporter.frame("responses"), exporter.frame("likert")
    return responses, (likert if len(likert) else None)


def _run_source(spec: str):
    """--run [NAME=]RUN: the method is NAME, else the run's reward; the clip identity names
    the checkpoint, so a retrained run is rendered again."""
    from functools import partial
    from pathlib import Path

    from training.clips import Source
    from training.config import EnvConfig
    from training.joint import RunError, latest_checkpoint, read_config, run_digest
    from training.policy import TrainedPolicy

    name, _, path = spec.rpartition("=")
    run = Path(path)
    try:
        config = read_config(run)
        ckpt = latest_checkpoint(run)
    except RunError as exc:
        raise click.BadParameter(str(exc), param_hint="--run") from exc
    physics = dataclasses.replace(config.env, reward=registry.CONTROL, omega=None)
    if physics != EnvConfig():
        raise click.BadParameter(f"{run} was trained in another scene/physics config than the "
                                 "clip sets are rendered in", param_hint="--run")
    identity = f"run:{run.resolve()}:{ckpt.iteration}:{run_digest(run)}"
    return Source(name or config.reward, identity, partial(TrainedPolicy, run))


def _sources(controllers: tuple[str, ...], runs: tuple[str, ...]):
    from training.clips import Source
    from training.controllers import ScriptedController

    sources = []
    for spec in controllers:
        name, _, kind = spec.rpartition("=")
        if kind != "scripted":
            raise click.BadParameter(f"unknown controller {kind!r} (known: scripted)",
                                     param_hint="--controller")
        sources.append(Source(name or kind, f"controller:{kind}", ScriptedController))
    for spec in runs:
        sources.append(_run_source(spec))
    if not sources:
        raise click.UsageError("give --controller scripted or --run NAME=RUN")
    if len({s.method for s in sources}) != len(sources):
        raise click.UsageError("each method needs its own name: --controller NAME=scripted")
    return sources


def _render_config(width: int, height: int, fps: int, crop: str) -> RenderConfig:
    """--crop as RenderConfig.crop: none, the workspace box, or four fractions."""
    plain = RenderConfig(width=width, height=height, fps=fps)
    if crop == "none":
        return plain
    if crop == "workspace":
        from training.clips import workspace_crop
        from training.config import EnvConfig

        return dataclasses.replace(plain, crop=workspace_crop(EnvConfig(), plain))
    try:
        box = tuple(float(v) for v in crop.split(","))
        if len(box) != 4:
            raise ValueError("four numbers, L,T,R,B")
        return dataclasses.replace(plain, crop=(box[0], box[1], box[2], box[3]))
    except ValueError as exc:
        raise click.BadParameter(f"{crop!r}: {exc}", param_hint="--crop") from exc


@main.command()
@click.option("--run", "runs", multiple=True, metavar="[NAME=]RUN",
              help="A trained run directory (repeat for several methods in one set).")
@click.option("--controller", "controllers", multiple=True, metavar="[NAME=]scripted",
              help="A scripted controller as a method (repeatable; NAME labels it).")
@click.option("--set", "set_name", required=True, help="Clip-set name (a folder under --out).")
@click.option("--per-category", default=30, show_default=True,
              help="Successful scenarios per category and method.")
@click.option("--seed", type=int,
              help="Scenario seed. Without one a random seed is drawn and written only to "
                   "the manifest: a study's seed must stay secret, since it regenerates "
                   "every scenario's true goal.")
@click.option("--width", default=RenderConfig.width, show_default=True)
@click.option("--height", default=RenderConfig.height, show_default=True)
@click.option("--fps", default=RenderConfig.fps, show_default=True)
@click.option("--crop", default="none", show_default=True, metavar="none|workspace|L,T,R,B",
              help="Render only part of the camera's frame, zoomed to fill the video: "
                   "'workspace' is the box around the goals and the tool's start area (the "
                   "balls about 1.3x bigger, for studies on phones); L,T,R,B are fractions "
                   "of the whole frame with R - L = B - T.")
@click.option("--workers", default=max(1, (os.cpu_count() or 1)), show_default=True,
              help="Rendering processes.")
@click.option("--out", default="clips", show_default=True, type=click.Path(file_okay=False))
def render(runs, controllers, set_name, per_category, seed, width, height, fps, crop, workers,
           out) -> None:
    """Render a clip set: H.264 clips of the seeded test set and their manifest.

    Takes the first --per-category scenarios of each category on which each method
    succeeds (skipped ones are listed in the manifest) and skips clips whose inputs are
    unchanged since the last run. A practice set is a set of its own (another --set and
    --seed).
    """

    from tqdm import tqdm

    _choose_gl_backend()
    from contracts.manifest import Manifest
    from training.clips import SelectionError, build_clip_set, clip_set_seed

    sources = _sources(controllers, runs)
    settings = _render_config(width, height, fps, crop)
    if seed is None:
        seed = clip_set_seed(os.path.join(out, set_name))
    try:
        manifest = build_clip_set(sources, set_name, out, per_category, seed, render=settings,
                                  workers=workers, progress=tqdm)
    except SelectionError as exc:  # a method that cannot fill its categories
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        _interrupted("the clips encoded so far are kept; the same command renders the rest "
                     "(with the same scenario seed)")
    click.echo(f"{len(manifest.clips)} clips, {len(manifest.skipped)} skipped scenarios "
               f"-> {Manifest.path(os.path.join(out, set_name))}")


def _int_list(text: str) -> tuple[int, ...]:
    """"1-5" or "1,2,7" as a tuple of ints."""
    try:
        if "-" in text and "," not in text:
            a, b = (int(v) for v in text.split("-", 1))
            return tuple(range(a, b + 1))
        return tuple(int(v) for v in text.split(","))
    except ValueError as exc:
        raise click.BadParameter(f"{text!r}: give seeds as 1-5 or 1,2,7") from exc


def _bundle(folder, dest: str | None) -> None:
    """`--bundle`: the median seeds copied to `dest` (nothing without the option)."""
    if not dest:
        return
    from pathlib import Path

    from legible.sweep_report import NotComplete, bundle

    try:
        chosen = bundle(folder, Path(dest))
    except NotComplete as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo("bundled to " + dest + ": " + ", ".join(f"{m} seed {s}" for m, s in chosen.items()))


def _option_value(text: str):
    """A --set value as JSON where it parses (numbers, true/false), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


@main.command()
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Sweep folder: runs/, sweep.json, report.md / report.html, summary.json.")
@_methods_option("Methods to train, comma-separated (FastApp is the reference).")
@click.option("--seeds", default="1-5", show_default=True, help="Training seeds: 1-5 or 1,2,7.")
@click.option("--recipe", "recipe_file", type=click.Path(exists=True, dir_okay=False),
              help="JSON file {\"recipe\": {...}, \"method_recipe\": {METHOD: {...}}} of "
                   "training options (default: the bundled recipe, legible/policies.py).")
@click.option("--set", "overrides", multiple=True, metavar="NAME=VALUE",
              help="A training option for every method, e.g. --set iterations=2 (repeat).")
@click.option("--episodes", default=1000, show_default=True,
              help="Random scenarios per evaluation seed.")
@click.option("--eval-seeds", default="101,102", show_default=True,
              help="Evaluation seeds of the random scenarios.")
@click.option("--test-seed", default=None, type=int,
              help="Seed of the study test set (default: one no choice was made on).")
@click.option("--per-category", default=30, show_default=True,
              help="Study test set: successes per category and method.")
@click.option("--address", help="A running Ray cluster (the address `ray start --head` prints); "
                                "default: a local Ray started by this command.")
@click.option("--cpus-per-trial", default=1, show_default=True,
              help="CPUs of each trial (torch's threads are set to them).")
@click.option("--max-cpus", type=int, help="CPUs of the local Ray (default: all; leave one "
                                           "free to keep working beside the sweep).")
@click.option("--report-only", is_flag=True, help="Rewrite the report from the folder; train nothing.")
@click.option("--bundle", "bundle_dir", type=click.Path(file_okay=False),
              help="Then copy each method's median seed (the bundling rule, README \"The "
                   "sweep\") to DIR/<method>; needs every trial done.")
def sweep(out, methods, seeds, recipe_file, overrides, episodes, eval_seeds, test_seed,
          per_category, address, cpus_per_trial, max_cpus, report_only, bundle_dir) -> None:
    """Train methods × seeds on Ray, evaluate and measure every run, report across seeds.

    A rerun (after Ctrl-C or a killed driver) finishes what is missing and retrains nothing
    that is done; each trial's training resumes from its last finished iteration.
    """
    from pathlib import Path

    from legible.policies import method_recipe
    from legible.sweep import TEST_SEED, SweepError, SweepSpec, run_sweep
    from legible.sweep_report import write_report
    from training.joint import RunError

    folder = Path(out)
    if report_only:
        if not (folder / "sweep.json").exists():
            raise click.ClickException(f"{out} is not a sweep folder (no sweep.json)")
        write_report(folder)
        click.echo(f"report: {folder / 'report.md'}")
        _bundle(folder, bundle_dir)
        return
    spec = SweepSpec(methods=methods, method_recipe=method_recipe(methods),
                     seeds=_int_list(seeds), episodes=episodes, eval_seeds=_int_list(eval_seeds),
                     test_seed=TEST_SEED if test_seed is None else test_seed,
                     per_category=per_category)
    if recipe_file:
        data = json.loads(Path(recipe_file).read_text())
        spec = dataclasses.replace(spec, recipe=data.get("recipe", spec.recipe),
                                   method_recipe=data.get("method_recipe", spec.method_recipe))
    extra = dict(o.split("=", 1) for o in overrides if "=" in o)
    if len(extra) != len(overrides):
        raise click.BadParameter("give NAME=VALUE", param_hint="--set")
    if extra:
        spec = dataclasses.replace(spec, recipe={**spec.recipe, **{
            k.replace("-", "_"): _option_value(v) for k, v in extra.items()}},
            method_recipe={m: {k: v for k, v in o.items() if k.replace("_", "-") not in extra
                               and k not in extra} for m, o in spec.method_recipe.items()})
    _choose_gl_backend()
    try:
        errors = run_sweep(folder, spec, address=address, cpus_per_trial=cpus_per_trial,
                           max_cpus=max_cpus, echo=lambda t: click.echo(t, err=True))
    except (SweepError, RunError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        _interrupted(f"finished iterations and stages are kept. Continue with the same "
                     f"command: legible sweep --out {out} ...")
    summary = write_report(folder)
    click.echo(f"{summary['trials_done']} trials done; report: {folder / 'report.md'}")
    if not errors:
        _bundle(folder, bundle_dir)
    if errors:
        raise click.ClickException(f"{len(errors)} trial(s) failed: " + "; ".join(
            f"{k}: {v}" for k, v in errors.items()))


if __name__ == "__main__":
    main()
