"""One command-line tool, `legible`, with a subcommand per job.

Subcommands import their modules lazily, so `legible --help` stays instant and a missing
optional part only affects its own command.
"""

from __future__ import annotations

import json
import os
import sys

import click

os.environ.setdefault("MUJOCO_GL", "egl")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """Legible robot motion: train planners, render clips, run the human study, analyse it."""


@main.command()
@click.option("--episodes", default=3, show_default=True, help="Episodes per category.")
@click.option("--seed", default=0, show_default=True, help="Scenario seed.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON line instead of a table.")
def demo(episodes: int, seed: int, as_json: bool) -> None:
    """Run the demo: scripted reaches on seeded scenarios of every category.

    (Until the study server exists, the demo runs the scripted controller in the simulated
    scene and prints what happened in each episode.)
    """
    from tqdm import tqdm

    from training.evaluate import run_scripted

    results = run_scripted(seed=seed, per_category=episodes, progress=tqdm)
    if as_json:
        click.echo(json.dumps(results))
        return
    click.echo(f"{'scenario':<24} {'outcome':<9} {'steps':>5} {'path m':>7}")
    for r in results["episodes"]:
        click.echo(f"{r['scenario']:<24} {r['outcome']:<9} {r['steps']:>5} {r['path_length']:>7.3f}")
    click.echo(f"success rate {results['success_rate']:.3f} over {len(results['episodes'])} episodes")


def _not_built(name: str, issue: str):
    @main.command(name=name, context_settings={"ignore_unknown_options": True},
                  help=f"{issue} (not built yet).")
    @click.argument("args", nargs=-1, type=click.UNPROCESSED)
    def command(args: tuple[str, ...]) -> None:
        click.echo(f"legible {name}: not built yet ({issue}).", err=True)
        sys.exit(2)

    return command


for _name, _issue in [
    ("train", "Train a planner with Algorithm 1"),
    ("evaluate", "Evaluate a trained run"),
    ("render", "Render a clip set for the study"),
    ("serve", "Serve the study"),
    ("admin", "Manage admin accounts"),
    ("export", "Export a study's tidy CSV files"),
    ("analyze", "Analyse a study: Tables II-III, plots, report"),
]:
    _not_built(_name, _issue)


if __name__ == "__main__":
    main()
