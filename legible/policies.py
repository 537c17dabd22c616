"""The three trained policies as clip sources: the bundled ones, or a folder of runs.

`legible demo` and `legible reproduce` render from the same three runs (README, "Bundled
policies"); the clip identity names each run's checkpoint, so a retrained run is rendered
again and an unchanged one is not.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from contracts.names import METHODS
from contracts.resources import shipped_folder

#: The bundled policies (README "Bundled policies"), in the checkout or the installed wheel.
BUNDLED = shipped_folder("legible", "policies")

#: How the bundled policies were trained (`make policies` passes the same options, a test
#: holds the two together): `legible train` options shared by all three (60 PPO updates per
#: iteration of Algorithm 1, 32 envs, seed 1) and each method's own. TrajDist trains with
#: the safety shield looking 1.2 s ahead (ResidualConfig.shield_lookahead_s; 1 s collided
#: in 2.3 % of random scenarios) and one iteration more, which its bend needs under it.
BUNDLED_RECIPE = {"updates_per_iteration": 60, "envs": 32, "seed": 1}
METHOD_RECIPE: dict[str, dict[str, float]] = {
    "fastapp": {"iterations": 4}, "effdist": {"iterations": 4},
    "trajdist": {"iterations": 5, "shield_lookahead": 1.2}}


def recipe_args(options: dict[str, float]) -> list[str]:
    """`legible train` options, as the command line (and the Makefile) spells them."""
    return [f"--{k.replace('_', '-')}={v}" for k, v in options.items()]


def complete(root: Path) -> bool:
    """Whether `root` holds a trained run for every method."""
    return all((root / m / "config.json").exists() for m in METHODS)


def run_source(run: Path, tag: str, method: str):
    """A run directory as a clip source; `tag` names it in the clip identity (not its
    path, so a moved folder renders nothing again), with its last checkpoint and digest."""
    from training.clips import Source
    from training.joint import latest_checkpoint, run_digest
    from training.policy import TrainedPolicy

    return Source(method, f"run:{tag}:{method}:{latest_checkpoint(run).iteration}:"
                          f"{run_digest(run)}", partial(TrainedPolicy, run))


def policy_sources(root: Path, tag: str) -> list:
    """One clip source per method, from the runs root/<method>."""
    return [run_source(root / m, tag, m) for m in METHODS]
