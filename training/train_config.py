"""Every default of a training run (`legible train`, Algorithm 1) in one place: PPO, the
predictor's schedule, the curriculum, and `TrainConfig`, what a run directory's config.json
holds; and the training options by name that the command line, the recipes and the sweeps
set (`TRAIN_FIELDS`). The simulation's own configs are in training/config.py.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Self, get_args, get_type_hints

from contracts import methods
from training.config import (
    BASES,
    OPTION,
    EnvConfig,
    PredictorConfig,
    ResidualConfig,
    ScriptedConfig,
    TrainingOption,
    _Stored,
    option,
    refuse_unknown_keys,
    upgrade_env_dict,
)


@dataclass(frozen=True)
class PredictorTrainingConfig:
    """The predictor's training schedule (Algorithm 1, lines 13–16)."""

    lr: float = 3e-3
    batch_size: int = 256
    #: Optimiser steps per predictor-training phase.
    steps: int = field(default=600, metadata=option(
        "Optimiser steps per predictor training.", name="predictor_steps", cli=False))
    #: Fraction of the buffer's trajectories held out for validation (whole trajectories, so
    #: overlapping windows of one trajectory never sit on both sides).
    val_fraction: float = 0.2
    #: At most this many windows are cut from the buffer (a random subset beyond it).
    max_windows: int = 200_000


@dataclass(frozen=True)
class PPOConfig:
    """PPO (Algorithm 2) through Stable-Baselines3: γ from the paper, the rest from the usual
    MuJoCo settings (SB3 zoo / CleanRL), chosen by the learning curves (docs/methods.md, "Learning")."""

    #: Not the paper's 1e-3, which learned far worse here (docs/methods.md, "Learning").
    learning_rate: float = field(default=3e-4, metadata=option("PPO's learning rate."))
    gamma: float = 0.99
    #: Decisions per environment per update (× envs × action_repeat control steps).
    n_steps: int = field(default=32, metadata=option(
        "Decisions per environment per PPO update."))
    batch_size: int = 512
    n_epochs: int = 10
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    #: Hidden layers of the policy (and, separately, of the value network).
    hidden: tuple[int, ...] = (64, 64)
    #: Initial log standard deviation of the (state-independent) Gaussian policy: on the
    #: scripted base e^−1 · 0.2 m ≈ 7 cm of exploration at the tool tip.
    log_std_init: float = -1.0
    #: Running normalisation of the rewards (the observations are always normalised).
    norm_reward: bool = True
    #: Generalised state-dependent exploration (SB3 `use_sde`): noise that stays coherent
    #: over a rollout, which the slow arm needs from scratch and which made a residual on
    #: the scripted reach collide (docs/methods.md, "Learning"). None: on without a base, off with
    #: one (`TrainConfig.sde`).
    use_sde: bool | None = None
    #: Control steps each policy decision is held for (see training/sb3_env.py): 1 s, so
    #: that one decision moves the tip measurably under the acceleration limit (docs/methods.md,
    #: "Learning").
    action_repeat: int = field(default=10, metadata=option(
        "Control steps each policy decision is held."))


@dataclass(frozen=True)
class CurriculumConfig:
    """Arrival-radius curriculum: training starts with goals that count as reached from
    `start` metres and tightens the radius by `factor` after every PPO update whose success
    rate exceeds `target`, down to the task's own radius (RewardConfig.arrival_distance).

    Random exploration almost never brings the tool within 5 cm of a ball without hitting
    something first, so from scratch PPO learns to keep still; a wide radius first teaches
    heading for the goal. The rewards are the paper's throughout; evaluation, clips and the
    success figures always use the task's radius."""

    start: float = 0.35
    target: float = 0.5
    factor: float = 0.9


@dataclass(frozen=True)
class TrainConfig(_Stored):
    """One `legible train` run (Algorithm 1): what `config.json` of a run directory holds.

    The reward of iterations 2+ and its ω are the env's (`env.reward`, `env.omega`):
    iteration 1 always trains with FastApp (`env_config`)."""

    iterations: int = field(default=3, metadata=option("Iterations of Algorithm 1."))
    #: PPO updates per iteration; one update = n_steps × envs environment steps.
    updates_per_iteration: int = field(default=300, metadata=option(
        "PPO updates per iteration."))
    envs: int = field(default=32, metadata=option("Parallel environments."))
    seed: int = field(default=0, metadata=option("Seed of everything random in the run."))
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    predictor_training: PredictorTrainingConfig = field(default_factory=PredictorTrainingConfig)
    #: None: no curriculum (goals count as reached at the task's radius from the start).
    #: A policy without a base needs it (`legible train --base none --curriculum`); on the
    #: scripted base it hurts (docs/methods.md, "Learning").
    curriculum: CurriculumConfig | None = None
    #: The controller whose reach the policy's action bends (residual RL,
    #: training/residual.py); None: the policy alone commands the joints, as in the paper.
    base: str | None = "scripted"
    #: How the policy bends the base's reach (training/residual.py).
    residual: ResidualConfig = field(default_factory=ResidualConfig)
    #: The scripted base's planner settings (with base "scripted").
    scripted: ScriptedConfig = field(default_factory=ScriptedConfig)

    def __post_init__(self) -> None:
        if self.base is not None and self.base not in BASES:
            raise ValueError(f"base must be one of {', '.join(BASES)} or None, not {self.base!r}")
        if self.iterations < 1 or self.updates_per_iteration < 1 or self.envs < 1:
            raise ValueError("iterations, updates per iteration and envs must be at least 1")

    @property
    def reward(self) -> str:
        """The legibility reward the run is for (that of iterations 2+)."""
        return self.env.reward

    @property
    def predictor(self) -> PredictorConfig:
        return self.env.predictor

    @property
    def sde(self) -> bool:
        """Whether PPO explores with gSDE (PPOConfig.use_sde, or by the base when None)."""
        return self.ppo.use_sde if self.ppo.use_sde is not None else self.base is None

    def env_config(self, iteration: int) -> EnvConfig:
        """Iteration 1 trains with FastApp only (Algorithm 1); later ones with the chosen reward."""
        if iteration == 1 and self.env.reward != methods.CONTROL:
            return dataclasses.replace(self.env, reward=methods.CONTROL, omega=None)
        return self.env

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        if isinstance(data.get("env"), dict):
            data = {**data, "env": upgrade_env_dict(data["env"])}
        return super().from_dict(data)


def get_field(config: Any, path: str) -> Any:
    """The (dotted) field `path` of a config, e.g. "residual.shield_lookahead_s"."""
    for name in path.split("."):
        config = getattr(config, name)
    return config


def with_field(config: Any, path: str, value: Any) -> Any:
    """`config` with the (dotted) field `path` set to `value`, nested dataclasses rebuilt."""
    head, _, rest = path.partition(".")
    if rest:
        value = with_field(getattr(config, head), rest, value)
    return dataclasses.replace(config, **{head: value})


class TrainOption(NamedTuple):
    """A training option as the command line, the recipes and the sweeps see it."""

    #: The (dotted) TrainConfig field it sets.
    path: str
    #: The field's declaration of it (training/config.py, `option`).
    spec: TrainingOption
    #: The type of its values.
    kind: type


def _options(config: Any, prefix: str = "") -> Iterator[tuple[str, TrainOption]]:
    hints = get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value, spec = getattr(config, f.name), f.metadata.get(OPTION)
        if spec is not None:
            kinds = [k for k in get_args(hints[f.name]) if k is not type(None)]
            yield spec.name or f.name, TrainOption(prefix + f.name, spec,
                                                   kinds[0] if kinds else hints[f.name])
        elif dataclasses.is_dataclass(value):
            yield from _options(value, f"{prefix}{f.name}.")


#: Every training option by name (as a recipe spells it; `legible train --NAME` with
#: hyphens), found in the config fields that declare one (`option`): the one place that
#: ties options, recipes (legible/policies.py) and sweeps to the config.
TRAIN_OPTIONS: dict[str, TrainOption] = dict(_options(TrainConfig()))
#: A training option's name → the TrainConfig field it sets.
TRAIN_FIELDS: dict[str, str] = {name: o.path for name, o in TRAIN_OPTIONS.items()}


def train_config(options: dict[str, Any], base: TrainConfig | None = None) -> TrainConfig:
    """A TrainConfig from training options by name (TRAIN_FIELDS); a clear error for an
    unknown one."""
    config = base or TrainConfig()
    for name, value in options.items():
        if name not in TRAIN_FIELDS:
            raise ValueError(f"unknown training option {name!r}; known: "
                             + ", ".join(TRAIN_FIELDS))
        config = with_field(config, TRAIN_FIELDS[name], value)
    return config


#: The training's configs (training/config.py has the simulation's).
TRAIN_CONFIG_KINDS = refuse_unknown_keys(globals(), __name__)
