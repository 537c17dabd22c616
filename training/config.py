"""Every default of the simulation in one place.

The paper fixes a few numbers (velocity and acceleration limits, rewards, reward weights);
the rest are our choices, written down here so that a run directory can store them and a
change never needs a code edit. `EnvConfig` is frozen and hashable so that it can key caches
(the compiled model) and so that a clip manifest can carry a stable hash of it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

ARM_JOINTS: tuple[str, ...] = (
    "robot0:shoulder_pan_joint",
    "robot0:shoulder_lift_joint",
    "robot0:upperarm_roll_joint",
    "robot0:elbow_flex_joint",
    "robot0:forearm_roll_joint",
    "robot0:wrist_flex_joint",
    "robot0:wrist_roll_joint",
)

REWARDS: tuple[str, ...] = ("fastapp", "effdist", "trajdist")

CATEGORIES: tuple[str, ...] = ("same_side", "different_side", "middle")

#: Controllers a policy's action can be a residual on (training/residual.py).
BASES: tuple[str, ...] = ("scripted",)


@dataclass(frozen=True)
class SceneConfig:
    """Geometry of the tabletop scene (metres, world frame: x away from the robot, z up)."""

    n_goals: int = 3
    goal_radius: float = 0.03
    #: Table centre (x, y) and half-extents (x, y, z); the top is at z = 2 * half_z.
    table_center: tuple[float, float] = (1.30, 0.75)
    table_half_size: tuple[float, float, float] = (0.30, 0.50, 0.20)
    #: Fixed pose of the mobile base and of the torso lift joint (the paper's arm sits still).
    base_pos: tuple[float, float, float] = (0.69, 0.75, 0.0)
    torso_lift: float = 0.20
    #: Red tool held in the closed gripper, along the gripper's x axis; its tip is ζᴱ.
    tool_start: float = 0.0
    tool_length: float = 0.14
    tool_radius: float = 0.015
    tool_tip_length: float = 0.035  # the pointed end of the tool
    #: Where the goal balls may lie (x, y ranges on the table top) and how far apart.
    goal_x: tuple[float, float] = (1.12, 1.42)
    goal_y: tuple[float, float] = (0.42, 1.08)
    min_goal_separation: float = 0.20
    #: Where the tool tip may start (a box above the table) and how far from any goal.
    start_x: tuple[float, float] = (1.02, 1.45)
    start_y: tuple[float, float] = (0.35, 1.15)
    start_height: tuple[float, float] = (0.12, 0.45)
    min_start_goal_distance: float = 0.20
    #: A start keeps every part of the arm this far from the table and the floor: random
    #: configurations that graze the table are not fair starts.
    start_clearance: float = 0.04
    #: The participant's camera: a person seated across the table, looking at the robot.
    camera_pos: tuple[float, float, float] = (2.45, 0.75, 1.25)
    camera_lookat: tuple[float, float, float] = (1.10, 0.75, 0.50)
    camera_fovy: float = 45.0

    @property
    def table_top(self) -> float:
        return 2.0 * self.table_half_size[2]


@dataclass(frozen=True)
class PhysicsConfig:
    """Integration and actuation.

    The arm is driven by MuJoCo `intvelocity` actuators: the control is the commanded joint
    velocity, integrated into a position set-point that a critically damped servo tracks.
    The 10 ms timestep (10 substeps per 0.1 s control period) is what makes the env fast; the
    tests show that contacts with the table and between links are still detected at it.
    """

    timestep: float = 0.01
    control_period: float = 0.1
    integrator: str = "implicitfast"
    servo_kp: float = 5000.0
    servo_dampratio: float = 2.0
    joint_armature: float = 1.0
    joint_damping: float = 0.0

    @property
    def substeps(self) -> int:
        n = round(self.control_period / self.timestep)
        if n < 1 or abs(n * self.timestep - self.control_period) > 1e-9:
            raise ValueError(
                f"control_period {self.control_period} must be a whole multiple of "
                f"timestep {self.timestep}"
            )
        return n


@dataclass(frozen=True)
class LimitsConfig:
    """Paper §III-C2: v ∈ (−0.5, 0.5) rad/s and acc ∈ (−0.1, 0.1) rad/s²."""

    max_velocity: float = 0.5
    max_acceleration: float = 0.1
    #: The limiter commands at most this fraction of each limit. The servo tracks the
    #: command with a small error (inertial coupling between the joints adds up to ~12 % to
    #: a joint's velocity change); the margin keeps what the arm *does* within the limits.
    command_fraction: float = 0.8


@dataclass(frozen=True)
class RewardConfig:
    """Paper §III-C3 and §IV-B: r = r_task + ω·r_legible."""

    arrival_reward: float = 300.0
    collision_reward: float = -30.0
    arrival_distance: float = 0.05
    omega: dict[str, float] = field(
        default_factory=lambda: {"fastapp": 20.0, "effdist": 30.0, "trajdist": 30.0}
    )
    #: EffDist / TrajDist time constant: exp(−t / time_constant).
    time_constant: float = 30.0

    def __hash__(self) -> int:  # dict field: hash its sorted items
        return hash((self.arrival_reward, self.collision_reward, self.arrival_distance,
                     tuple(sorted(self.omega.items())), self.time_constant))


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an episode; passed whole to the env's constructor."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    reward: str = "fastapp"
    #: None: use rewards.omega[reward]; a number overrides it.
    omega: float | None = None
    max_episode_steps: int = 250
    #: Past end-effector positions in the observation and in the predictor's input.
    history_len: int = 10
    #: Predicted future positions (the predictor's output horizon, used by TrajDist).
    prediction_len: int = 20
    #: Size of the predictor's encoder state in the observation (2 layers × 8 units).
    encoder_state_dim: int = 16

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)}, not {self.reward!r}")
        if self.scene.n_goals < 2:
            raise ValueError("a legibility task needs at least 2 goals")

    @property
    def legibility_weight(self) -> float:
        return self.rewards.omega[self.reward] if self.omega is None else float(self.omega)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "EnvConfig":
        """Inverse of `to_dict` (JSON turns tuples into lists; this turns them back)."""
        parts = {"scene": SceneConfig, "physics": PhysicsConfig, "limits": LimitsConfig,
                 "rewards": RewardConfig}
        values = dict(data)
        for name, kind in parts.items():
            if name in values:
                values[name] = kind(**{k: tuple(v) if isinstance(v, list) else v
                                       for k, v in values[name].items()})
        return cls(**values)

    def config_hash(self) -> str:
        """A short stable digest: two configs that simulate the same episodes hash equal."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class RenderConfig:
    """How a clip is rendered and encoded (see training/clips.py)."""

    width: int = 640
    height: int = 480
    fps: int = 30
    #: Still frames before the motion starts and after it arrives (seconds).
    hold_start_s: float = 0.5
    hold_end_s: float = 0.5
    #: Shadows cost ~6x the frame time on the CPU (Mesa llvmpipe) for little legibility.
    shadows: bool = False
    #: x264 constant rate factor (lower is better quality, larger files).
    crf: int = 20


@dataclass(frozen=True)
class PredictorConfig:
    """Network size and training schedule; the defaults are the paper's (2 × 8 GRU, 10 → 20)."""

    history_len: int = 10
    horizon: int = 20
    layers: int = 2
    units: int = 8
    lr: float = 3e-3
    batch_size: int = 256
    #: Optimiser steps per predictor-training phase (Algorithm 1, lines 13–16).
    steps: int = 600
    #: Fraction of the buffer's trajectories held out for validation (whole trajectories, so
    #: overlapping windows of one trajectory never sit on both sides).
    val_fraction: float = 0.2
    #: At most this many windows are cut from the buffer (a random subset beyond it).
    max_windows: int = 200_000

    @property
    def state_dim(self) -> int:
        return self.layers * self.units


@dataclass(frozen=True)
class PPOConfig:
    """PPO (Algorithm 2) through Stable-Baselines3: γ from the paper, the rest from the usual
    MuJoCo settings (SB3 zoo / CleanRL), chosen by the learning curves in the README."""

    #: The paper's 1e-3 learned 7x worse here: 6 % success at 5 cm after 4.0 M steps, against
    #: 44 % after 2.5 M steps at 3e-4 (same seed and schedule; README, "Learning").
    learning_rate: float = 3e-4
    gamma: float = 0.99
    #: Decisions per environment per update (× envs × action_repeat control steps).
    n_steps: int = 64
    batch_size: int = 512
    n_epochs: int = 10
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    #: Hidden layers of the policy (and, separately, of the value network).
    hidden: tuple[int, ...] = (64, 64)
    #: Initial log standard deviation of the (state-independent) Gaussian policy.
    log_std_init: float = -1.0
    #: Running normalisation of the rewards (the observations are always normalised).
    norm_reward: bool = True
    #: Generalised state-dependent exploration (SB3 `use_sde`): noise that stays coherent
    #: over a rollout. From scratch (base None) the slow arm needs it; as a residual on the
    #: scripted reach it made 15–25 % of the training episodes collide against 1–2 % with
    #: plain Gaussian noise. None: on without a base, off with one (`TrainConfig.sde`).
    use_sde: bool | None = None
    #: Control steps each policy decision is held for (see training/sb3_env.py).
    action_repeat: int = 5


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
class TrainConfig:
    """One `legible train` run (Algorithm 1): what `config.json` of a run directory holds."""

    reward: str = "fastapp"
    #: None: the paper's ω for the reward (RewardConfig.omega).
    omega: float | None = None
    iterations: int = 3
    #: PPO updates per iteration; one update = n_steps × envs environment steps.
    updates_per_iteration: int = 300
    envs: int = 32
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    #: None: no curriculum (goals count as reached at the task's radius from the start).
    #: A policy without a base needs it (`legible train --base none --curriculum`); on the
    #: scripted base it hurts: the residual learnt for the wide radius's short episodes
    #: drove the arm into the table once the radius shrank (collisions 2 % → 45 %).
    curriculum: CurriculumConfig | None = None
    #: The controller whose command the policy's action is added to (residual RL,
    #: training/residual.py); None: the policy alone commands the joints, as in the paper.
    #: From scratch PPO reached 56 % success after 4 M steps here (README, "Learning"), far
    #: from the 95 % the bundled policies need; on the scripted reach it starts near 99 %
    #: and the legibility reward shapes the motion from the first update.
    base: str | None = "scripted"
    #: The policy's action (in ±max_velocity) is scaled by this before it is added to the
    #: base's command. A 7-joint arm magnifies joint noise at the tool tip: exploring at
    #: 0.135 rad/s on the full scale made half the episodes collide; at 0.1 the bundled
    #: policies bend the base's path by a few centimetres (README, "Bundled policies").
    residual_scale: float = 0.1

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)}, not {self.reward!r}")
        if self.base is not None and self.base not in BASES:
            raise ValueError(f"base must be one of {', '.join(BASES)} or None, not {self.base!r}")
        if self.iterations < 1 or self.updates_per_iteration < 1 or self.envs < 1:
            raise ValueError("iterations, updates per iteration and envs must be at least 1")
        if (self.env.history_len, self.env.prediction_len, self.env.encoder_state_dim) != (
                self.predictor.history_len, self.predictor.horizon, self.predictor.state_dim):
            raise ValueError("the predictor's history, horizon and state size must match the "
                             "environment's history_len, prediction_len and encoder_state_dim")

    @property
    def sde(self) -> bool:
        """Whether PPO explores with gSDE (PPOConfig.use_sde, or by the base when None)."""
        return self.ppo.use_sde if self.ppo.use_sde is not None else self.base is None

    def env_config(self, iteration: int) -> EnvConfig:
        """Iteration 1 trains with FastApp only (Algorithm 1); later ones with the chosen reward."""
        reward = "fastapp" if iteration == 1 else self.reward
        omega = self.omega if reward == self.reward else None
        return dataclasses.replace(self.env, reward=reward, omega=omega)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        values = dict(data)
        values["env"] = EnvConfig.from_dict(values.get("env", {}))
        ppo = dict(values.get("ppo", {}))
        if "hidden" in ppo:
            ppo["hidden"] = tuple(ppo["hidden"])
        values["ppo"] = PPOConfig(**ppo)
        values["predictor"] = PredictorConfig(**values.get("predictor", {}))
        if values.get("curriculum") is not None:
            values["curriculum"] = CurriculumConfig(**values["curriculum"])
        return cls(**values)
