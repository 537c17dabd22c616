"""`legible sweep` and `legible reproduce`: the long experiments (Ray sweeps over seeds, the
paper's Section V end to end)."""

from __future__ import annotations

import dataclasses
import json

import click

from legible.commands.analysis import BOTS, POWER, bot_config, bot_options
from legible.commands.common import (
    choose_gl_backend,
    draft_option,
    int_list,
    interrupted,
    main,
    methods_option,
    observer_list,
)


@main.command()
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Output folder: every stage's results, and report.md / report.html.")
@methods_option("Methods to compare, comma-separated (FastApp is the reference; a planner "
                "such as dragan needs no training).")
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
              callback=observer_list,
              help="Observers the bots play, one study each; calibrated:FILE plays a "
                   "`legible calibrate` observer (calibrated:paper: the one fitted to the "
                   "paper's Table II).")
@click.option("--episodes", default=8000, show_default=True,
              help="Random motions per method for the Section V figures (the paper: 8000).")
@click.option("--db", "db_url", help="Database URL, e.g. postgresql+psycopg://... (default: "
              "SQLite OUT/study.db; never LEGIBLE_DATABASE_URL, so a study's own database is "
              "not filled with bots).")
@click.option("--seed", type=int, help="Clip-set seed (default: drawn once and recorded).")
@click.option("--delay", default=BOTS.observer_config.reaction_delay_s, show_default=True,
              help="Bots' reaction delay (s).")
@bot_options
@click.option("--power-simulations", default=POWER.simulations, show_default=True,
              help="Resampled studies per participant count in the power section.")
@click.option("--workers", type=int, help="Processes for evaluation and rendering "
                                          "[default: every CPU].")
@draft_option("the study's clips")
@click.option("--quiet", is_flag=True, help="No progress bars.")
def reproduce(out, methods, train, seeds, per_category, participants, observers, episodes, db_url, seed,
              delay, power_simulations, workers, draft, quiet, **noise) -> None:
    """The paper's Section V end to end: evaluate, render, run a bot study on the real
    server, analyse, and report our figures beside the paper's (OUT/report.html).

    Every stage resumes from what OUT holds: after Ctrl-C, run the same command again.
    """
    from pathlib import Path

    choose_gl_backend()
    from legible.reproduce import ReproduceConfig, ReproduceError, Reproduction

    try:
        if seeds != 1 and not train:
            raise click.BadParameter("--seeds needs --train", param_hint="--seeds")
        bots = bot_config(BOTS.observers, delay, None, **noise)  # per study: its observer
        config = ReproduceConfig(
            Path(out), train, methods, per_category=per_category, seeds=seeds,
            participants=participants, observers=observers, episodes=episodes, db_url=db_url,
            seed=seed, bots=bots, power_simulations=power_simulations, progress=not quiet,
            **({"workers": workers} if workers else {}), **({"render": draft} if draft else {}))
        files = Reproduction(config).run_all()
    except (ReproduceError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        interrupted(f"what is done is kept. Continue with the same command (legible "
                    f"reproduce --out {out} ...)")
    click.echo(f"report: {files['report.html']} ({files['report.md']}); "
               f"comparison: {files['comparison.csv']}")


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
@methods_option("Methods to train, comma-separated (FastApp is the reference).",
                trained_only=True)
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
              help="Then copy each method's median seed to DIR/METHOD (the bundling rule: "
                   'docs/methods.md, "Across training seeds"); needs every trial done.')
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
    from training.run_dir import RunError

    folder = Path(out)
    if report_only:
        if not (folder / "sweep.json").exists():
            raise click.ClickException(f"{out} is not a sweep folder (no sweep.json)")
        write_report(folder)
        click.echo(f"report: {folder / 'report.md'}")
        _bundle(folder, bundle_dir)
        return
    spec = SweepSpec(methods=methods, method_recipe=method_recipe(methods),
                     seeds=int_list(seeds), episodes=episodes, eval_seeds=int_list(eval_seeds),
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
    choose_gl_backend()
    try:
        errors = run_sweep(folder, spec, address=address, cpus_per_trial=cpus_per_trial,
                           max_cpus=max_cpus, echo=lambda t: click.echo(t, err=True))
    except (SweepError, RunError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except KeyboardInterrupt:
        interrupted(f"finished iterations and stages are kept. Continue with the same "
                    f"command: legible sweep --out {out} ...")
    summary = write_report(folder)
    click.echo(f"{summary['trials_done']} trials done; report: {folder / 'report.md'}")
    if not errors:
        _bundle(folder, bundle_dir)
    if errors:
        raise click.ClickException(f"{len(errors)} trial(s) failed: " + "; ".join(
            f"{k}: {v}" for k, v in errors.items()))
