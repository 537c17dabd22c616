"""`legible train`, `legible evaluate` and `legible render`: the planners, from training to
browser-ready clips."""

from __future__ import annotations

import dataclasses
import json
import os

import click

from contracts import methods as registry
from legible.commands.common import (
    DB_OPTION,
    choose_gl_backend,
    clips_in_use,
    interrupted,
    main,
)
from training.config import BASES, RenderConfig
from training.train_config import (
    TRAIN_OPTIONS,
    CurriculumConfig,
    TrainConfig,
    get_field,
    with_field,
)


def _with_default(text: str, default) -> str:
    return text if default is None else f"{text}  [default: {default}]"


def _train_options(command):
    """`legible train`'s flags, one per training option the config fields declare
    (training/train_config.py, TRAIN_OPTIONS)."""
    for name, o in reversed(TRAIN_OPTIONS.items()):
        if not o.spec.cli:
            continue
        kind = click.Choice(list(o.spec.choices())) if o.spec.choices else o.kind
        command = click.option(f"--{name.replace('_', '-')}", o.path.replace(".", "__"),
                               type=kind, default=None,
                               help=_with_default(o.spec.help,
                                                  get_field(TrainConfig(), o.path)))(command)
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

    from training.joint import train as run_training
    from training.run_dir import FIGURE_FILE, METRICS_FILE, RunError, read_config, start_run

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
        interrupted(f"the last finished iteration is saved. Continue with: "
                    f"legible train --resume --out {out}")
    click.echo(f"done: {last} (metrics: {out_dir / METRICS_FILE}, plots: "
               f"{out_dir / FIGURE_FILE})")


@main.command()
@click.argument("run", required=False)
@click.option("--controller", metavar="scripted|PLANNER[:FIELD=VALUE,...]",
              help="Evaluate the scripted reach or a planner method (e.g. dragan, "
                   "dragan:kappa=0.5) instead of a trained run.")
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

    from training.run_dir import EVALUATION_FILE, RunError

    try:
        if compare:
            _compare(compare, figure, scenario_key)
            return
        if bool(run) == bool(controller):
            raise click.UsageError("give a RUN directory or --controller scripted (or a "
                                   "planner)")
        if run:
            from training.policy import run_source

            source = run_source(Path(run))  # a RunError says what is wrong with RUN
        else:
            source = _controller_source(controller)
        if tracks_file:
            _tracks(source, tracks_file, per_category, set_seed)
            return
        from training.evaluate import evaluate as run_eval
        from training.sources import source_env

        agent = source.make_controller()
        summary, _ = run_eval(agent, source_env(agent), episodes, seed, progress=not as_json)
    except RunError as exc:
        raise click.ClickException(str(exc)) from exc
    summary = {"run": run or f"controller:{controller}", "seed": seed, **summary}
    if run:
        (Path(run) / EVALUATION_FILE).write_text(json.dumps(summary, indent=1))
    if not as_json:
        for key, value in summary.items():
            shown = f"{value:.4g}" if isinstance(value, float) else value
            click.echo(f"{key:<18} {shown}")
    click.echo(json.dumps(summary))


def _tracks(source, out: str, per_category: int, seed: int) -> None:
    """`legible evaluate --tracks`: one method's study test set as a tracks-only manifest,
    with the clip ids `legible render` would give the same source (its --run / --controller
    identity), and beside it each motion's legibility (Dragan & Srinivasa's L) as CSV."""
    from pathlib import Path

    from study.analysis.manifest import track
    from study.reproduction import motion_rows
    from training.clips import build_track_set
    from training.sources import SelectionError

    try:
        manifest = build_track_set([source], out, per_category, seed)
    except SelectionError as exc:
        raise click.ClickException(str(exc)) from exc
    motions = motion_rows(track(c) for c in manifest.clips)
    measures = Path(out).with_suffix(".legibility.csv")
    motions.to_csv(measures, index=False)
    click.echo(f"{out}: {len(manifest.clips)} tracks of {source.method} "
               f"({len(manifest.skipped)} scenarios skipped); motion legibility "
               f"{motions.motion_legibility.mean():.3f} (per clip: {measures})")


def _compare(runs: tuple[str, str, str], figure: str | None, scenario_key: str) -> None:
    from pathlib import Path

    from training.config import EnvConfig
    from training.plots import fig6
    from training.scenarios import scenario

    if not figure:
        raise click.UsageError("--compare needs --figure out.png")
    sources = [_run_source(r) for r in runs]
    try:
        seed, category, index = scenario_key.split("/")
        sc = scenario(int(seed), category, int(index), EnvConfig())
    except ValueError as exc:
        raise click.UsageError(f"--scenario: {exc}") from exc
    episodes = fig6(sources, [sc], Path(figure))
    click.echo(f"{figure}: " + ", ".join(f"{m} {e.outcome}" for m, e in episodes.items()))


def _run_source(spec: str):
    """--run [NAME=]RUN: the method is NAME, else the run's reward (training/run_dir.py
    gives its identity and refuses a run trained in another scene)."""
    from pathlib import Path

    from training.policy import run_source
    from training.run_dir import RunError

    name, _, path = spec.rpartition("=")
    try:
        return run_source(Path(path), name or None)
    except RunError as exc:
        raise click.BadParameter(str(exc), param_hint="--run") from exc


def _controller_source(spec: str):
    """--controller [NAME=]KIND[:FIELD=VALUE,...]: the scripted reach, or a planner method
    of the registry with its config's fields set (e.g. dragan:kappa=0.5)."""
    from legible.policies import planner_source
    from training.sources import scripted_source

    name, _, rest = spec.partition("=") if "=" in spec.split(":")[0] else ("", "", spec)
    kind, _, settings = rest.partition(":")
    known = ("scripted", *registry.planner_methods())
    if kind not in known:
        raise click.BadParameter(f"unknown controller {kind!r} (known: {', '.join(known)})",
                                 param_hint="--controller")
    if kind == "scripted":
        if settings:
            raise click.BadParameter("the scripted reach takes no settings",
                                     param_hint="--controller")
        return scripted_source(name or kind)
    try:
        fields = {k.strip(): _number(v) for k, v in
                  (item.split("=", 1) for item in settings.split(",") if item.strip())}
        return planner_source(kind, **fields) if not name else dataclasses.replace(
            planner_source(kind, **fields), method=name)
    except (TypeError, ValueError) as exc:
        raise click.BadParameter(f"{spec!r}: {exc}", param_hint="--controller") from exc


def _number(text: str) -> float | int:
    value = float(text)
    return int(value) if value.is_integer() and "." not in text else value


def _named_sources(text: str | None) -> list:
    """--methods a,b: each method's bundled policy or planner (legible/policies.py)."""
    from legible.policies import BUNDLED, missing, policy_sources

    names = tuple(dict.fromkeys(n.strip() for n in (text or "").split(",") if n.strip()))
    try:
        for name in names:
            registry.get(name)
    except registry.MethodError as exc:
        raise click.BadParameter(str(exc), param_hint="--methods") from exc
    absent = missing(BUNDLED, names) if names else []
    if absent:
        raise click.BadParameter(f"no bundled policy for {', '.join(absent)} in {BUNDLED}; "
                                 "give its run with --run NAME=RUN", param_hint="--methods")
    return policy_sources(BUNDLED, names) if names else []


def _sources(controllers: tuple[str, ...], runs: tuple[str, ...]):
    sources = [_controller_source(spec) for spec in controllers]
    sources += [_run_source(spec) for spec in runs]
    if not sources:
        raise click.UsageError("give --controller scripted (or a planner) or --run NAME=RUN")
    if len({s.method for s in sources}) != len(sources):
        raise click.UsageError("each method needs its own name: --controller NAME=scripted")
    return sources


def _render_config(width: int, height: int, fps: int, crop: str, shadows: bool = False,
                   antialias: int = RenderConfig.antialias) -> RenderConfig:
    """--crop as RenderConfig.crop: none, the workspace box, or four fractions."""
    plain = RenderConfig(width=width, height=height, fps=fps, shadows=shadows,
                         antialias=antialias)
    if crop == "none":
        return plain
    if crop == "workspace":
        from training.config import EnvConfig
        from training.participant_view import workspace_crop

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
@click.option("--controller", "controllers", multiple=True,
              metavar="[NAME=]scripted|PLANNER[:FIELD=VALUE,...]",
              help="The scripted reach or a planner method (e.g. dragan, dragan:kappa=0.5) as "
                   "a method (repeatable; NAME labels it).")
@click.option("--methods", "method_names", metavar="A,B,...",
              help="Methods by name: a trained one's bundled policy, a planner's own (e.g. "
                   "fastapp,effdist,trajdist,dragan); with --run / --controller or alone.")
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
@click.option("--shadows/--no-shadows", default=RenderConfig.shadows, show_default=True,
              help="The key light's shadows: the arm's shadow on the table shows the tool's "
                   "height and which ball it is over; on the CPU each frame takes longer "
                   "(docs/clips.md, \"Clips\").")
@click.option("--antialias", default=RenderConfig.antialias, show_default=True,
              type=click.IntRange(0, 16),
              help="Anti-aliasing samples per pixel; 0 renders hard edges about 3-5x faster "
                   "on the CPU (drafts).")
@click.option("--workers", default=max(1, (os.cpu_count() or 1)), show_default=True,
              help="Rendering processes.")
@click.option("--out", default="clips", show_default=True, type=click.Path(file_okay=False))
@DB_OPTION
def render(runs, controllers, method_names, set_name, per_category, seed, width, height, fps,
           crop, shadows, antialias, workers, out, db_url) -> None:
    """Render a clip set: H.264 clips of the seeded test set and their manifest.

    Takes the first --per-category scenarios of each category on which each method
    succeeds (skipped ones are listed in the manifest) and skips clips whose inputs are
    unchanged since the last run. A practice set is a set of its own (another --set and
    --seed). Clips of an earlier selection are deleted, except those a study in the
    database (--db) shows.
    """

    from tqdm import tqdm

    choose_gl_backend()
    from contracts.manifest import Manifest
    from training.clips import build_clip_set, clip_set_seed
    from training.sources import SelectionError

    sources = _named_sources(method_names) + (_sources(controllers, runs)
                                               if controllers or runs else [])
    if not sources:
        raise click.UsageError("give --methods, --run NAME=RUN or --controller scripted")
    if len({s.method for s in sources}) != len(sources):
        raise click.UsageError("each method once: a name in --methods and in --run/--controller")
    settings = _render_config(width, height, fps, crop, shadows, antialias)
    if seed is None:
        seed = clip_set_seed(os.path.join(out, set_name))
    keep = clips_in_use(db_url, set_name)
    try:
        manifest = build_clip_set(sources, set_name, out, per_category, seed, render=settings,
                                  workers=workers, progress=tqdm, keep=keep)
    except SelectionError as exc:  # a method that cannot fill its categories
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        interrupted("the clips encoded so far are kept; the same command renders the rest "
                    "(with the same scenario seed)")
    click.echo(f"{len(manifest.clips)} clips, {len(manifest.skipped)} skipped scenarios "
               f"-> {Manifest.path(os.path.join(out, set_name))}")
