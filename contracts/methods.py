"""The method registry: a study's methods, each declared once.

A method is what produced a clip: a legibility reward that a residual policy is trained
with (the paper's FastApp, EffDist, TrajDist), or a planner that needs no training (Dragan
& Srinivasa's legible trajectory optimisation, `dragan`). Everything that differs
between methods is declared here, in one `MethodSpec`, and read everywhere else: the env's
reward (training/env.py), ω in every run's config (training/config.py), whether the env runs
the predictor's decoder, the training recipe (legible/policies.py, the Makefile, the
sweep), the names tables and figures print (study/analysis/tables.py), the paper comparison (only
the methods the paper has), the demo and reproduce (the default methods). A fourth method
is one `register(...)` call (docs/methods.md, "Adding a method").

The registry lives in `contracts` because every layer needs the names, and `contracts`
imports nothing heavy: a reward is an entry point ("module:function", the way Gymnasium
registers an env) resolved by the training layer when it builds an env, or a callable.
Packages can add methods through the `legible.methods` entry-point group: each entry is a
module (or a function) whose import registers its methods; the registry loads the group on
first use, so spawned render workers and Ray trials see the same methods as the driver.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

__all__ = ["CONTROL", "MethodError", "MethodSpec", "adopt", "default_methods", "display_name",
           "extras", "get", "names", "order", "paper_methods", "planner_methods", "register", "resolve",
           "trained_methods", "unregister"]

#: The method every other is compared with (Tables II–III, H1, the sweep's differences),
#: and the reward of Algorithm 1's first iteration: FastApp, plain progress to the goal.
CONTROL = "fastapp"


class MethodError(ValueError):
    """An unknown method name, or a second declaration of one."""


@dataclass(frozen=True)
class MethodSpec:
    """Everything that makes a method what it is.

    `reward` is the per-step legibility reward r_legible, batched: a function of a
    `training.rewards.RewardInputs` that returns one value per env. It is an entry point
    ("package.module:function") or the function itself; None for a method that is not
    trained. `omega` is its weight ω in r = r_task + ω·r_legible (written into every run's
    config, so it is part of the run's digest). `recipe` holds its own `legible train`
    options (TRAIN_FIELDS names) on top of the shared recipe (legible/policies.py).
    """

    name: str
    display: str
    reward: str | Callable[..., Any] | None = None
    omega: float = 0.0
    #: Whether the reward reads the predictor's forecast (the env runs the decoder only then).
    needs_predictions: bool = False
    recipe: Mapping[str, float] = field(default_factory=dict)
    #: One of the paper's methods: its Table II has them, H1 and H2 are about them.
    paper: bool = False
    #: In the commands' default set (`--methods`, the demo, reproduce, `make policies`).
    default: bool = True
    #: A method that is not trained (a planner): an entry point ("module:function") or a
    #: callable that makes its clip source, `factory(method_name, **settings)` returning a
    #: `training.sources.Source` (the settings are its config's fields).
    source: str | Callable[..., Any] | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.isidentifier() or self.name != self.name.lower():
            raise MethodError(f"a method name is a lower-case identifier, not {self.name!r}")
        if (self.reward is None) == (self.source is None):
            raise MethodError(f"method {self.name!r} needs a reward (a trained policy) or a "
                              "source (a planner), not both or neither")

    @property
    def trained(self) -> bool:
        """Whether the method is a reward a policy is trained with."""
        return self.reward is not None


_BUILTIN = (
    MethodSpec("fastapp", "FastApp", "training.rewards:fast_app_step", omega=20.0,
               recipe={"iterations": 4}, paper=True),
    MethodSpec("effdist", "EffDist", "training.rewards:eff_dist_step", omega=30.0,
               recipe={"iterations": 4}, paper=True),
    # TrajDist trains one iteration more, which its bend needs under the 1.2 s shield.
    MethodSpec("trajdist", "TrajDist", "training.rewards:traj_dist_step", omega=30.0,
               needs_predictions=True, recipe={"iterations": 5}, paper=True),
    # Dragan & Srinivasa's legible trajectory optimisation (RSS 2013): the field's classic,
    # planned per scenario, not learned; not in the paper, so not in the default set.
    MethodSpec("dragan", "Dragan", source="training.dragan:dragan_source", default=False),
)
_REGISTRY: dict[str, MethodSpec] = {m.name: m for m in _BUILTIN}
_plugins_loaded = False


def _load_plugins() -> None:
    """Import the `legible.methods` entry points once (each registers its methods)."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for entry in entry_points(group="legible.methods"):
        loaded = entry.load()
        if callable(loaded):
            loaded()


def register(spec: MethodSpec) -> MethodSpec:
    """Add a method; a name that is taken is refused (unregister it first to redeclare)."""
    _load_plugins()
    if spec.name in _REGISTRY:
        raise MethodError(f"method {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a method that `register` added (the paper's cannot be removed)."""
    if name in {m.name for m in _BUILTIN}:
        raise MethodError(f"{name!r} is one of the built-in methods")
    _REGISTRY.pop(name, None)


def get(name: str) -> MethodSpec:
    """The method called `name`, or an error that lists the known ones."""
    _load_plugins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise MethodError(f"unknown method {name!r}; known: {', '.join(_REGISTRY)}") from None


def names() -> tuple[str, ...]:
    """Every registered method, the paper's first, in the paper's order."""
    _load_plugins()
    return tuple(_REGISTRY)


def planner_methods() -> tuple[str, ...]:
    """The methods that are planners (a clip source without a trained run)."""
    return tuple(n for n in names() if not _REGISTRY[n].trained)


def trained_methods() -> tuple[str, ...]:
    """The methods that are rewards (what `legible train --reward` takes)."""
    return tuple(n for n in names() if _REGISTRY[n].trained)


def default_methods() -> tuple[str, ...]:
    """The methods commands use when none are named (the paper's three unless a method
    declares otherwise)."""
    return tuple(n for n in names() if _REGISTRY[n].default)


def paper_methods() -> tuple[str, ...]:
    """The paper's methods, in its order (FastApp, EffDist, TrajDist)."""
    return tuple(n for n in names() if _REGISTRY[n].paper)


def display_name(name: str) -> str:
    """How tables and figures print a method; an unregistered name prints as it is (a
    clip set may come from elsewhere)."""
    _load_plugins()
    spec = _REGISTRY.get(name)
    return spec.display if spec else name


def order(methods: Iterable[str]) -> list[str]:
    """`methods` in registry order, then any unregistered ones in their own order."""
    given = list(dict.fromkeys(methods))
    known = [n for n in names() if n in given]
    return known + [m for m in given if m not in known]


def extras() -> tuple[MethodSpec, ...]:
    """The methods registered besides the built-in ones: what a spawned worker is given
    (`adopt`), since a test's or a notebook's `register` call does not run there."""
    builtin = {m.name for m in _BUILTIN}
    return tuple(m for m in _REGISTRY.values() if m.name not in builtin)


def adopt(specs: Iterable[MethodSpec]) -> None:
    """Register `specs` in a worker process, skipping those it already knows."""
    for spec in specs:
        if spec.name not in names():
            register(spec)


def resolve(target: str | Callable[..., Any] | None) -> Callable[..., Any]:
    """An entry point "module:attribute" → the attribute (a callable passes through)."""
    if target is None:
        raise MethodError("this method has no such entry point (a planner has no reward, "
                          "a trained method no source)")
    if callable(target):
        return target
    module, _, attribute = target.partition(":")
    if not attribute:
        raise MethodError(f"an entry point is 'module:attribute', not {target!r}")
    return getattr(importlib.import_module(module), attribute)
