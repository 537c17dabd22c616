"""The trained policies as clip sources: the bundled ones, or a folder of runs.

`legible demo` and `legible reproduce` render from one run per default method (docs/results.md,
"The bundled policies"); a run's clip identity (training/run_dir.py) names its checkpoint and
weights, so a retrained run is rendered again and an unchanged one is not.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from contracts import methods
from contracts.resources import shipped_folder

#: The bundled policies (docs/results.md, "The bundled policies"), in the checkout or the installed wheel.
BUNDLED = shipped_folder("legible", "policies")

#: The bundled recipe: the `legible train` options every method shares (60 PPO updates per
#: iteration of Algorithm 1, 32 envs, seed 1 unless a sweep sets another, the safety shield
#: looking 1.2 s ahead); each method adds its own (`MethodSpec.recipe`,
#: contracts/methods.py). One look-ahead for all: with 1.0 s for FastApp and EffDist,
#: EffDist's seeds collided in 1.2-2.4 % of random scenarios against a 2 % bound, and a
#: shared look-ahead lets a seed's trials share TrajDist's iteration 1 (docs/results.md,
#: "Across training seeds"). The bundled runs are the median seeds of a five-seed sweep of it
#: (policies/bundled-from.json).
BUNDLED_RECIPE: dict[str, Any] = {"updates_per_iteration": 60, "envs": 32, "seed": 1,
                                  "shield_lookahead": 1.2}


def method_recipe(names: tuple[str, ...] | None = None) -> dict[str, dict[str, Any]]:
    """Each method's own training options, from its declaration."""
    return {m: dict(methods.get(m).recipe) for m in (names or methods.default_methods())
            if methods.get(m).trained}


def missing(root: Path, names: tuple[str, ...] | None = None) -> list[str]:
    """The trained methods among `names` (default: the default ones) without a run in
    `root` (a planner needs none)."""
    from training.run_dir import CONFIG_FILE

    wanted = [m for m in (names or trained_defaults()) if methods.get(m).trained]
    return [m for m in wanted if not (root / m / CONFIG_FILE).exists()]


def trained_defaults() -> tuple[str, ...]:
    """The default methods that are trained policies (one run each in a policies folder)."""
    return tuple(m for m in methods.default_methods() if methods.get(m).trained)


def policy_sources(root: Path, names: tuple[str, ...] | None = None) -> list:
    """One clip source per method (the trained defaults unless named): a trained method's
    run from root/<method>, a planner's from its registered factory (no run needed)."""
    from training.policy import run_source

    return [run_source(root / m, m) if methods.get(m).trained else planner_source(m)
            for m in (names or trained_defaults())]


def planner_source(method: str, **settings: Any):
    """A planner method's clip source, its config's fields set by `settings`."""
    return methods.resolve(methods.get(method).source)(method, **settings)
