"""Build the tabletop scene from gymnasium-robotics' Fetch asset files.

The MJCF and meshes are loaded from the installed `gymnasium_robotics` package (MIT licence,
`envs/assets/LICENSE.md` there), never copied. Their Fetch model is a mobile robot moved by a
mocap weld with no arm actuators; we turn it into a fixed arm:

- the mocap body, its weld, the base slide joints, the torso lift, head and finger joints are
  removed (base, torso and head are static, the gripper is closed around the tool);
- each of the 7 arm joints gets an `intvelocity` actuator: its control is the commanded joint
  velocity, integrated into a set-point that a critically damped position servo tracks, with
  gravity compensation so that the servo does not fight gravity;
- a red tool is fixed in the gripper, its tip is the site `tool_tip` (the end-effector ζᴱ);
- our own table, floor, lights and the participant's camera are added; goal balls are mocap
  bodies with visual-only geoms, so each of many `MjData` sharing one model has its own goals.

Every contact the compiled model can produce is a collision in the paper's sense (arm vs
table, floor, the robot's static body, or another arm link), so "any contact" is the
collision test. MuJoCo already skips parent-child pairs and pairs of static bodies, and
the asset excludes three more. The pairs of `APART` are excluded as well: no joint
configuration the arm can take brings them within their margin (proven by
training/scene/separation.py, re-proven by tests/test_separation.py), so they can never make
a contact in the physics, while their bounding volumes overlapped in most configurations
and sent them to the narrow phase at every collision pass (a fifth of its time).
Excluding them changes no contact: the physics and every result are the same, bit for bit.
The padded model of the checks keeps them (`build_padded_model`).
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from training.config import ARM_JOINTS, EnvConfig, PhysicsConfig, SceneConfig

TOOL_TIP_SITE = "tool_tip"
CAMERA_NAME = "participant"
GOAL_BODY = "goal{}"

#: Joints of the asset that we fix (the paper moves the 7 arm joints only).
_FIXED_JOINTS = (
    "robot0:slide0", "robot0:slide1", "robot0:slide2", "robot0:torso_lift_joint",
    "robot0:head_pan_joint", "robot0:head_tilt_joint",
    "robot0:r_gripper_finger_joint", "robot0:l_gripper_finger_joint",
)

#: Bodies that move with the arm (they get gravity compensation).
_ARM_BODIES = (
    "robot0:shoulder_pan_link", "robot0:shoulder_lift_link", "robot0:upperarm_roll_link",
    "robot0:elbow_flex_link", "robot0:forearm_roll_link", "robot0:wrist_flex_link",
    "robot0:wrist_roll_link", "robot0:gripper_link", "robot0:r_gripper_finger_link",
    "robot0:l_gripper_finger_link",
)

#: Robot body pairs (names without the "robot0:" prefix) that are apart in every joint
#: configuration: `separation.prove_apart` proves each, in at most 70,000 boxes (pairs that
#: need more are left in: they are far apart and rarely reach the narrow phase anyway).
APART = (
    ("base_link", "shoulder_pan_link"),
    ("shoulder_pan_link", "estop_link"),
    ("shoulder_pan_link", "laser_link"),
    ("shoulder_lift_link", "estop_link"),
    ("shoulder_lift_link", "laser_link"),
    ("base_link", "shoulder_lift_link"),
    ("head_pan_link", "shoulder_pan_link"),
    ("head_tilt_link", "shoulder_pan_link"),
    ("shoulder_pan_link", "torso_fixed_link"),
    ("wrist_flex_link", "l_gripper_finger_link"),
    ("wrist_flex_link", "r_gripper_finger_link"),
    ("shoulder_lift_link", "torso_fixed_link"),
    ("wrist_flex_link", "gripper_link"),
    ("forearm_roll_link", "l_gripper_finger_link"),
    ("forearm_roll_link", "r_gripper_finger_link"),
    ("upperarm_roll_link", "estop_link"),
    ("upperarm_roll_link", "laser_link"),
    ("head_tilt_link", "shoulder_lift_link"),
    ("elbow_flex_link", "wrist_flex_link"),
    ("head_pan_link", "shoulder_lift_link"),
    ("shoulder_pan_link", "upperarm_roll_link"),
    ("forearm_roll_link", "wrist_roll_link"),
    ("base_link", "upperarm_roll_link"),
    ("shoulder_lift_link", "elbow_flex_link"),
    ("forearm_roll_link", "gripper_link"),
    ("upperarm_roll_link", "forearm_roll_link"),
    ("upperarm_roll_link", "torso_fixed_link"),
    ("elbow_flex_link", "l_gripper_finger_link"),
    ("elbow_flex_link", "r_gripper_finger_link"),
    ("shoulder_pan_link", "elbow_flex_link"),
    ("upperarm_roll_link", "wrist_flex_link"),
    ("elbow_flex_link", "estop_link"),
    ("elbow_flex_link", "wrist_roll_link"),
    ("elbow_flex_link", "laser_link"),
    ("elbow_flex_link", "gripper_link"),
    ("shoulder_lift_link", "forearm_roll_link"),
    ("upperarm_roll_link", "wrist_roll_link"),
)


def fetch_asset_dir() -> Path:
    """The installed gymnasium-robotics Fetch MJCF folder."""
    # Located, not imported: importing gymnasium_robotics registers (and prints about) its envs.
    found = importlib.util.find_spec("gymnasium_robotics")
    if found is None or not found.submodule_search_locations:
        raise FileNotFoundError("gymnasium-robotics is not installed: "
                                "`pip install gymnasium-robotics==1.4.2`")
    path = Path(found.submodule_search_locations[0]) / "envs" / "assets" / "fetch"
    if not (path / "robot.xml").exists():
        raise FileNotFoundError(
            f"gymnasium-robotics' Fetch assets are missing under {path}; "
            "reinstall with `pip install gymnasium-robotics==1.4.2`"
        )
    return path


def _look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> list[float]:
    """MuJoCo camera frame (x right, y up, looking along −z) that looks from pos to target."""
    forward = target - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return [*right, *up]


def build_spec(config: EnvConfig, exclude_apart: bool = True) -> mujoco.MjSpec:
    """The editable scene specification (compile it with `.compile()`); `exclude_apart`:
    leave the pairs of `APART` out of collision detection."""
    scene, physics = config.scene, config.physics
    spec = mujoco.MjSpec.from_file(str(fetch_asset_dir() / "reach.xml"))
    spec.modelname = "legible_tabletop"
    _configure_options(spec, physics)
    _make_fixed_arm(spec, scene, physics)
    _add_tool(spec, scene)
    _add_world(spec, scene)
    for first, second in APART if exclude_apart else ():
        exclude = spec.add_exclude()
        exclude.bodyname1, exclude.bodyname2 = f"robot0:{first}", f"robot0:{second}"
    return spec


def _configure_options(spec: mujoco.MjSpec, physics: PhysicsConfig) -> None:
    spec.option.timestep = physics.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{physics.integrator.upper()}")
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    spec.visual.quality.shadowsize = 4096


def _make_fixed_arm(spec: mujoco.MjSpec, scene: SceneConfig, physics: PhysicsConfig) -> None:
    spec.delete(spec.body("robot0:mocap"))
    for eq in list(spec.equalities):
        spec.delete(eq)
    for name in _FIXED_JOINTS:
        spec.delete(spec.joint(name))
    for name in ("floor0", "table0"):  # the asset's own floor and table; ours follow
        spec.delete(spec.body(name))
    spec.delete(spec.geom("floor0"))

    spec.body("robot0:base_link").pos = list(scene.base_pos)
    torso = spec.body("robot0:torso_lift_link")
    torso.pos = [torso.pos[0], torso.pos[1], torso.pos[2] + scene.torso_lift]
    for body in _ARM_BODIES:
        spec.body(body).gravcomp = 1.0

    for name in ARM_JOINTS:
        joint = spec.joint(name)
        joint.damping = [physics.joint_damping, 0.0, 0.0]
        joint.armature = physics.joint_armature
        joint.stiffness = [0.0, 0.0, 0.0]  # the asset's forearm-roll spring would fight the servo
        joint.frictionloss = 0.0
        act = spec.add_actuator()
        act.name = name.replace("robot0:", "").replace("_joint", "")
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_intvelocity(kp=physics.servo_kp, dampratio=physics.servo_dampratio,
                               inheritrange=joint.limited == mujoco.mjtLimited.mjLIMITED_TRUE)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # limits are applied in control.py


def _add_tool(spec: mujoco.MjSpec, scene: SceneConfig) -> None:
    gripper = spec.body("robot0:gripper_link")
    tool = spec.material("tool_mat") or spec.add_material()
    tool.name = "tool_mat"
    tool.rgba = [0.85, 0.08, 0.06, 1.0]
    tool.specular = 0.3
    # A cylindrical shaft ending in a cone: the tip is a point, so its image is exactly the
    # projection of the end-effector (a rounded end would blur it by the tool's radius).
    start, end = scene.tool_start, scene.tool_start + scene.tool_length
    neck = end - scene.tool_tip_length
    shaft = gripper.add_geom()
    shaft.name = "tool"
    shaft.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    shaft.fromto = [start, 0, 0, neck, 0, 0]
    shaft.size = [scene.tool_radius, 0, 0]
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.column_stack([np.zeros_like(angles), scene.tool_radius * np.cos(angles),
                            scene.tool_radius * np.sin(angles)])
    cone = spec.add_mesh()
    cone.name = "tool_cone"
    cone.uservert = np.vstack([ring, [[scene.tool_tip_length, 0, 0]]]).ravel().tolist()
    tip = gripper.add_geom()
    tip.name = "tool_tip"
    tip.type = mujoco.mjtGeom.mjGEOM_MESH
    tip.meshname = "tool_cone"
    tip.pos = [neck, 0, 0]
    for geom in (shaft, tip):
        geom.material = "tool_mat"
        # The gripper's default class sets a white rgba, which would override the material.
        geom.rgba = list(tool.rgba)
        geom.mass = 0.025
    site = gripper.add_site()
    site.name = TOOL_TIP_SITE
    site.pos = [end, 0, 0]
    site.size = [0.004, 0, 0]
    site.rgba = [0, 0, 0, 0]


def _add_world(spec: mujoco.MjSpec, scene: SceneConfig) -> None:
    world = spec.worldbody
    # The asset's sky is green and its e-stop button red: in the participant's view only the
    # goal balls may be green and only the tool red.
    for texture in spec.textures:
        if texture.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
            texture.rgb1 = [0.78, 0.82, 0.88]
            texture.rgb2 = [0.55, 0.60, 0.68]
    spec.geom("robot0:estop_link").rgba = [0.25, 0.25, 0.25, 1.0]

    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [4, 4, 0.1]
    floor.material = "floor_mat"

    hx, hy, hz = scene.table_half_size
    table_body = world.add_body()
    table_body.name = "table"
    table_body.pos = [scene.table_center[0], scene.table_center[1], hz]
    table = table_body.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = [hx, hy, hz]
    table.material = "table_mat"

    goal_mat = spec.add_material()
    goal_mat.name = "goal_mat"
    goal_mat.rgba = [0.10, 0.80, 0.15, 1.0]
    for i in range(scene.n_goals):
        body = world.add_body()
        body.name = GOAL_BODY.format(i)
        body.mocap = True
        body.pos = [scene.table_center[0], scene.table_center[1],
                    scene.table_top + scene.goal_radius]
        ball = body.add_geom()
        ball.name = f"goal{i}"
        ball.type = mujoco.mjtGeom.mjGEOM_SPHERE
        ball.size = [scene.goal_radius, 0, 0]
        ball.material = "goal_mat"
        ball.contype = 0
        ball.conaffinity = 0

    for light in list(spec.lights):
        spec.delete(light)
    key = world.add_light()  # the participant's view sets its direction (RenderConfig)
    key.name = "key"
    key.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    key.pos = [1.6, 0.75, 3.0]
    key.dir = [-0.3, 0.0, -1.0]
    key.diffuse = [0.7, 0.7, 0.7]
    key.specular = [0.2, 0.2, 0.2]
    key.castshadow = True
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]

    cam = world.add_camera()
    cam.name = CAMERA_NAME
    cam.pos = list(scene.camera_pos)
    xyaxes = _look_at_xyaxes(np.array(scene.camera_pos, float),
                             np.array(scene.camera_lookat, float))
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = xyaxes
    cam.fovy = scene.camera_fovy


@functools.lru_cache(maxsize=8)
def build_model(config: EnvConfig) -> mujoco.MjModel:
    """The compiled model for a config (cached: compiling the meshes takes ~0.1 s)."""
    return build_spec(config).compile()


def build_padded_model(config: EnvConfig, clearance: float) -> mujoco.MjModel:
    """A private model whose table and floor are padded by `clearance` metres.

    A contact's margin is the larger of its two geoms', so in this model the arm "collides"
    as soon as it comes closer than the clearance to the table or the floor; the robot's own
    parts keep their margin (the shoulder sits 2 cm from the torso by design). Used for
    checks (fair starts, planned paths, the shield's look-ahead), never for the physics.
    It checks every pair, `APART`'s too: the look-ahead holds a velocity for a second and
    may test configurations far past the joint limits, where their proof does not reach.
    """
    model = build_spec(config, exclude_apart=False).compile()
    robot = np.array([model.body(b).name.startswith("robot0:") for b in model.geom_bodyid])
    world_fixed = model.body_weldid[model.geom_bodyid] == 0
    model.geom_margin[~robot & world_fixed] += clearance
    return model


def _consecutive(addresses: NDArray[np.int_]) -> slice:
    """Consecutive addresses as a slice; a model whose arm addresses are not is refused."""
    first = int(addresses[0])
    if not np.array_equal(addresses, np.arange(first, first + len(addresses))):
        raise ValueError(f"the arm's addresses are not consecutive: {addresses}")
    return slice(first, first + len(addresses))


class SceneIndex:
    """Ids and address arrays looked up once per model, so hot loops index arrays only."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.qpos_adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM_JOINTS])
        self.dof_adr = np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM_JOINTS])
        self.act_adr = np.arange(len(ARM_JOINTS))  # actuators are added in ARM_JOINTS order
        # The same addresses as slices (the builder adds the arm's joints and actuators one
        # after another): hot loops read and write views through them, where the arrays
        # gather and scatter. A gather's copy has numpy's own memory order (a column gather
        # is Fortran-ordered), which BLAS products see, so code that gathers keeps gathering.
        self.qpos_slice, self.dof_slice, self.act_slice = map(
            _consecutive, (self.qpos_adr, self.dof_adr, self.act_adr))
        jid = [model.joint(j).id for j in ARM_JOINTS]
        limited = model.jnt_limited[jid].astype(bool)
        ranges = model.jnt_range[jid].copy()
        ranges[~limited] = [-np.inf, np.inf]
        self.joint_range = ranges
        self.tool_tip = model.site(TOOL_TIP_SITE).id
        self.shoulder = model.body("robot0:shoulder_pan_link").id
        self.camera = model.camera(CAMERA_NAME).id
        n_goals = sum(1 for i in range(model.nbody) if model.body(i).name.startswith("goal"))
        self.goal_mocap = np.array(
            [model.body_mocapid[model.body(GOAL_BODY.format(i)).id] for i in range(n_goals)]
        )
