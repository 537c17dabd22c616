"""Every default of the simulation in one place (a training run's own are in
training/train_config.py).

The paper fixes a few numbers (velocity and acceleration limits, rewards, reward weights);
the rest are our choices, written down here so that a run directory can store them and a
change never needs a code edit. `EnvConfig` is frozen and hashable so that it can key caches
(the compiled model) and so that a clip manifest can carry a stable hash of it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Self

from pydantic import ConfigDict, TypeAdapter

from contracts import methods
from contracts.names import CATEGORIES, OBSERVER_BETA

__all__ = ["ARM_JOINTS", "BASES", "CATEGORIES", "CONFIG_KINDS", "DraganConfig", "EnvConfig",
           "LimitsConfig", "PhysicsConfig", "PredictorConfig", "RenderConfig", "ResidualConfig",
           "RewardConfig", "SceneConfig", "ScriptedConfig", "upgrade_env_dict"]

ARM_JOINTS: tuple[str, ...] = (
    "robot0:shoulder_pan_joint",
    "robot0:shoulder_lift_joint",
    "robot0:upperarm_roll_joint",
    "robot0:elbow_flex_joint",
    "robot0:forearm_roll_joint",
    "robot0:wrist_flex_joint",
    "robot0:wrist_roll_joint",
)

#: Controllers a policy's action can be a residual on (training/residual.py).
BASES: tuple[str, ...] = ("scripted",)


class TrainingOption(NamedTuple):
    """What makes a config field a training option (training/train_config.py,
    `TRAIN_OPTIONS`): `legible train --NAME`, a recipe's and a sweep's NAME."""

    help: str
    #: The option's name, default the field's own.
    name: str | None = None
    #: Whether `legible train` has a flag for it (recipes and sweeps take every option).
    cli: bool = True
    #: The values it may take, when the field's type does not say (read when asked).
    choices: Callable[[], Sequence[str]] | None = None


#: The key of a dataclass field's metadata that holds its TrainingOption.
OPTION = "training_option"


def option(help: str, name: str | None = None, cli: bool = True,
           choices: Callable[[], Sequence[str]] | None = None) -> dict[str, TrainingOption]:
    """A field's metadata making it a training option, declared where the field is."""
    return {OPTION: TrainingOption(help, name, cli, choices)}


class _Stored:
    """What a config that is written to disk (config.json, a clip's job) can do."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        """Inverse of `to_dict`, validated: pydantic builds the nested dataclasses, turns
        JSON's lists back into tuples, and refuses an unknown key or a wrong type."""
        return TypeAdapter(cls).validate_python(data)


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
    #: EffDist / TrajDist time constant: exp(−t / time_constant).
    time_constant: float = 30.0


@dataclass(frozen=True)
class PredictorConfig:
    """The motion predictor's shape; the defaults are the paper's (2 × 8 GRU, 10 → 20). The
    env's history, prediction horizon and encoder-state size are derived from it."""

    #: Past tool-tip positions in the predictor's input (and in the observation).
    history_len: int = 10
    #: Predicted future positions (used by TrajDist).
    horizon: int = 20
    layers: int = 2
    units: int = 8

    @property
    def state_dim(self) -> int:
        return self.layers * self.units


@dataclass(frozen=True)
class EnvConfig(_Stored):
    """Everything that defines an episode; passed whole to the env's constructor."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    reward: str = field(default=methods.CONTROL, metadata=option(
        "Legibility reward of iterations 2+ (iteration 1 is always FastApp).",
        choices=methods.trained_methods))
    #: The legibility weight ω of `reward`; None: the method's declared ω
    #: (contracts/methods.py), so `dataclasses.replace(env, reward=...)` takes the new
    #: method's. The env's identity (`config_hash`) holds the ω it computes with and nothing
    #: about other methods: registering a method changes no other env's clips.
    omega: float | None = field(default=None, metadata=option(
        "Legibility weight ω (default: the method's declared one)."))
    max_episode_steps: int = 250
    predictor: PredictorConfig = field(default_factory=PredictorConfig)

    def __post_init__(self) -> None:
        if self.reward not in methods.trained_methods():
            raise ValueError(f"reward must be one of {', '.join(methods.trained_methods())}, "
                             f"not {self.reward!r}")
        if self.scene.n_goals < 2:
            raise ValueError("a legibility task needs at least 2 goals")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        return super().from_dict(upgrade_env_dict(data))

    @property
    def legibility_weight(self) -> float:
        """ω: the env's own, else its method's declared one."""
        return float(methods.get(self.reward).omega if self.omega is None else self.omega)

    @property
    def history_len(self) -> int:
        """Past tool-tip positions in the observation: the predictor's input length."""
        return self.predictor.history_len

    @property
    def prediction_len(self) -> int:
        return self.predictor.horizon

    @property
    def encoder_state_dim(self) -> int:
        return self.predictor.state_dim


    def config_hash(self) -> str:
        """A short stable digest: two configs that simulate the same episodes hash equal.
        It reads this env's own fields, its ω written out (`legibility_weight`), and nothing
        else of the registry."""
        text = json.dumps({**self.to_dict(), "omega": self.legibility_weight}, sort_keys=True)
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
    #: The key light's shadows (a depth cue: where the tool is over the table). Off by
    #: default: on the CPU (Mesa llvmpipe) a frame takes about 4x as long
    #: (benchmarks/render.py --shadows, docs/clips.md, "Clips").
    shadows: bool = False
    #: x264 constant rate factor (lower is better quality, larger files).
    crf: int = 20
    #: Multisample anti-aliasing: samples per pixel of the off-screen buffer (MuJoCo's
    #: `offsamples`). 0 draws hard edges at a fifth of the time per frame on the CPU
    #: (Mesa llvmpipe: 3.4 ms instead of 17 ms at 160x120), for drafts and tests.
    antialias: int = 4
    #: The participant's view: what only the video shows, never the physics or the
    #: scenarios (training.participant_view.view_env). The camera stands where the scene's does on the
    #: floor and looks at the same point, so left and right (the categories) are unchanged,
    #: but 15 cm lower than the scene's 1.25 m: from there the forearm hides the tool over
    #: the far goals less often (not never). The tool is drawn 1.6x as thick as it is (its
    #: tip, the end-effector, stays where it is). Measured on 120 study clips by the tool's
    #: pixels in the last fifth of each motion: benchmarks/tool_visibility.py, docs/clips.md, "Clips".
    camera_height: float = 1.10
    tool_radius: float = 0.024
    #: The key light's direction: from straight above, so the tool's shadow falls on the
    #: table right under it (where it is over the table; the gap between tip and shadow is
    #: its height). The goal balls glow a little (`goal_emission`) so that the arm's
    #: shadow passing over one does not darken it.
    light_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    goal_emission: float = 0.7
    #: The parts of the tool that the arm hides are drawn over it at this opacity (an
    #: x-ray view, training/tool_xray.py; 0: off). On reaches that end with the wrist
    #: between the camera and the goal the gripper hid the tool in the last frames (3 of
    #: 120 study clips under 150 px on each of two scenario seeds, the worst at 0; with it,
    #: none under 450); a see-through gripper washed the red out to pink. Measured:
    #: benchmarks/tool_visibility.py, docs/clips.md, "Clips".
    hidden_tool_opacity: float = 0.6
    #: The part of the camera's frame that fills the video: (left, top, right, bottom) as
    #: fractions of the whole frame, of the video's aspect ratio. Rendered (the camera zooms
    #: and shifts its principal point), so the balls get bigger in pixels, not blurrier;
    #: `training.participant_view.workspace_crop` finds the box around the goals and the tool's reach.
    #: None: the whole frame.
    crop: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.camera_height <= 0 or self.tool_radius <= 0:
            raise ValueError(f"camera height ({self.camera_height}) and tool radius "
                             f"({self.tool_radius}) must be positive")
        if self.light_dir[2] >= 0:
            raise ValueError(f"light_dir {self.light_dir} must point down (negative z)")
        if not 0 <= self.antialias <= 16:
            raise ValueError(f"antialias ({self.antialias}) must be 0..16 samples per pixel")
        if not 0 <= self.hidden_tool_opacity <= 1:
            raise ValueError(f"hidden_tool_opacity ({self.hidden_tool_opacity}) must be "
                             "in [0, 1]")
        if self.crop is None:
            return
        left, top, right, bottom = self.crop
        if not (right > left and bottom > top):
            raise ValueError(f"crop {self.crop}: right must exceed left and bottom top")
        if abs((right - left) / (bottom - top) - 1) > 1e-3:  # fractions of a frame of that shape
            raise ValueError(f"crop {self.crop} does not keep the video's aspect ratio: "
                             "right - left must equal bottom - top")

    def identity(self) -> dict:
        """The settings that make a clip what it is (its id hashes them). A crop left unset
        and the default anti-aliasing are left out, so clips rendered before those options
        existed keep their ids."""
        settings = dataclasses.asdict(self)
        if settings["crop"] is None:
            del settings["crop"]
        if settings["antialias"] == type(self).antialias:
            del settings["antialias"]
        return settings


#: `--draft` (`legible demo`, `legible reproduce`): clips at half the default size and frame
#: rate, without anti-aliasing, rendered in about a tenth of the time; to try the flow (and
#: for the tests), not for a study.
DRAFT_RENDER = RenderConfig(width=320, height=240, fps=15, antialias=0)


@dataclass(frozen=True)
class ResidualConfig:
    """The task-space residual on the scripted reach (training/residual.py).

    The policy's action a ∈ [−1, 1]³ asks for the tool tip to be `scale`·a metres away from
    where the base's planned path puts it, fading out with the fraction of that path still
    ahead (so the reach still ends at the goal). Legibility lives in the tool tip's path, so
    a 3-D tip offset is what the rewards act on directly (docs/methods.md, "Learning", for why not
    joint-velocity residuals). The offset is mapped to joints by damped least squares (the
    minimum-norm joint change, so no null-space drift) and goes through the same limiter
    as any command.
    """

    #: The largest tip offset (m) per axis; the paper's legible paths bend 10–20 cm.
    scale: float = field(default=0.2, metadata=option(
        "Largest tool-tip offset (m) the policy may bend the base's reach by.",
        name="residual_scale"))
    #: 1/s: how fast the arm is pulled towards the offset path (the base's own tracking
    #: gain is 1/s; the acceleration limit is what really bounds it).
    gain: float = 2.0
    #: Damping of the least-squares inverse of the tip Jacobian (m).
    damping: float = 0.05
    #: Safety shield: where holding the bent command for this long (s) would bring the arm
    #: into contact on the base's padded collision model, the base's own (collision-checked)
    #: command is used instead for that step. 0 turns it off.
    shield_lookahead_s: float = field(default=1.0, metadata=option(
        "Safety shield: seconds a bent command is checked ahead for contact (0: off).",
        name="shield_lookahead"))
    #: Points checked along the look-ahead.
    shield_checks: int = 3

    def __post_init__(self) -> None:
        if self.scale <= 0 or self.gain <= 0 or self.damping <= 0:
            raise ValueError("residual scale, gain and damping must be positive")


@dataclass(frozen=True)
class ScriptedConfig:
    """The scripted reach's planner (training/controllers.py): IK to an aim point over the
    goal, a collision-checked straight joint path, timed inside the limits. Every policy
    on the scripted base rides on it, so it is part of each run's config.json."""

    #: The aim point sits this far above the goal's centre (arrival is within 5 cm).
    aim_offset: float = 0.02
    ik_iterations: int = 150
    ik_tolerance: float = 0.005  # m
    ik_damping: float = 0.05
    ik_seeds: int = 16
    seed_spread: float = 0.8  # rad, perturbation of the start used as further IK seeds
    #: Table and floor clearance kept along the planned path (m).
    clearance: float = 0.015
    path_checks: int = 60
    tracking_gain: float = 1.0  # 1/s, feedback on the joint tracking error
    #: The path is timed at these fractions of the limiter's speed and acceleration, a
    #: little inside its envelope so that the feedback has room to act.
    speed_fraction: float = 0.9
    accel_fraction: float = 0.9


@dataclass(frozen=True)
class DraganConfig:
    """The `dragan` planner (training/dragan.py, training/trajopt.py): Dragan & Srinivasa's
    legible trajectory optimisation of the tool tip's path over the scripted reach, which it
    bends and then follows through the residual policies' control path. All of it is part
    of the planner's clip identity (training/sources.py)."""

    #: The trust region: the bent path's squared-velocity cost is at most (1 + κ) times
    #: the scripted reach's. The default is chosen on a seed of its own (docs/results.md,
    #: "Dragan's planner beside the learned policies").
    kappa: float = 1.0
    #: Sine terms per axis (the path's degrees of freedom: 3 × terms).
    terms: int = 3
    #: The largest weight of a term (m): the bend stays within reach of the arm.
    max_offset: float = 0.25
    #: The goal inference whose legibility is maximised (contracts/names.py).
    beta: float = OBSERVER_BETA
    #: How close (m) the smooth joint path's tip must pass each waypoint of the optimised
    #: tip path.
    ik_tolerance: float = 0.01
    #: Where the bent path touches the padded scene or a joint limit, the bend is scaled by
    #: `shrink` up to `shrinks` times before the planner falls back to the scripted reach.
    shrink: float = 0.75
    shrinks: int = 6
    scripted: ScriptedConfig = field(default_factory=ScriptedConfig)
    residual: ResidualConfig = field(default_factory=ResidualConfig)

    def __post_init__(self) -> None:
        if self.kappa < 0 or self.terms < 1 or self.max_offset <= 0 or not 0 < self.shrink < 1:
            raise ValueError("dragan: kappa >= 0, terms >= 1, max_offset > 0, 0 < shrink < 1")


def upgrade_env_dict(data: dict[str, Any]) -> dict[str, Any]:
    """An env's stored dict as this version reads it. A config.json may carry a table of
    every registered method's ω (`rewards.omega`), of which only the env's own entry acts:
    the table goes, and its entry becomes the env's `omega` where it differs from the
    method's declared ω (where it is the same, None says so)."""
    rewards = data.get("rewards")
    if not isinstance(rewards, dict) or "omega" not in rewards:
        return data
    table = rewards["omega"]
    rewards = {k: v for k, v in rewards.items() if k != "omega"}
    data = {**data, "rewards": rewards}
    reward = data.get("reward", methods.CONTROL)
    if data.get("omega") is None and isinstance(table, dict) and reward in table \
            and reward in methods.names() and table[reward] != methods.get(reward).omega:
        data["omega"] = table[reward]
    return data


def refuse_unknown_keys(namespace: dict[str, Any], module: str) -> tuple[type, ...]:
    """Make every config dataclass a module declares refuse an unknown key when it is read
    from a dict (a recipe, a config.json, a planner's settings): found in the module, not
    listed, so a new config cannot be left out. Returns them."""
    kinds = tuple(v for v in list(namespace.values())
                  if isinstance(v, type) and dataclasses.is_dataclass(v) and v.__module__ == module)
    for kind in kinds:
        setattr(kind, "__pydantic_config__", ConfigDict(extra="forbid", strict=False))  # noqa: B010 (mypy: not a declared attribute)
    return kinds


#: The simulation's configs (training/train_config.py has the training's).
CONFIG_KINDS = refuse_unknown_keys(globals(), __name__)
