"""Proving that two bodies of the arm stay apart in every joint configuration.

Collision detection runs the narrow phase on every pair of geoms whose bounding volumes
overlap, and some pairs of links overlap there in every configuration while their surfaces
never come near (the head and the shoulder, the forearm and the wrist roll link): those
calls were about a fifth of a collision pass's time (docs/architecture.md, "Training's hot
path"). Such a pair can be excluded from collision detection without changing one contact
if it is *proven* that no configuration brings it within its margin; `prove_apart` is that
proof, and the scene excludes only the pairs it proves (training/scene/builder.py:
`APART`; tests/test_separation.py proves each of them again).

The proof is a branch and bound over the hinges between the two bodies (the joints above
both move them together and cannot change their distance). For a box of those joint
angles with centre θc and half-widths w, every point of the moving body's geom g is within
Σ_i R_ig w_i of where it is at θc, where R_ig bounds the distance of g's points from hinge
i's axis in any configuration: the fixed lengths from hinge i's anchor to the next one and
on to g's centre, plus g's bounding radius (a turn by δ about an axis moves a point at
distance r by at most r|δ|). So where the distance at θc, from `mj_geomDistance`, exceeds
margin + SLACK + Σ_i R_ig w_i, no configuration of the box touches; otherwise the box is
halved along its widest term, and a centre closer than margin + SLACK ends the proof
unproven.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

#: Distance every proven pair keeps beyond its margin (m): covers the distance query's
#: tolerance (`ccd_tolerance`, 1e-6 m) many times over.
SLACK = 1e-3
#: How far past its limits a limited hinge is taken (rad): the physics holds a joint at its
#: limit with a soft constraint, and the servo's set-point never leaves the range, so the
#: arm stays within a few milliradians of it (tests/test_separation.py measures it).
PAST_LIMIT = 0.1
#: Boxes examined before a proof gives up (the scene's pairs need at most ~10⁵).
MAX_BOXES = 200_000


@dataclass(frozen=True)
class Separation:
    proven: bool  # no joint configuration brings the bodies within margin + SLACK
    closest: float  # the smallest distance seen at a box centre (m)
    boxes: int  # boxes examined


def prove_apart(model: mujoco.MjModel, body1: str, body2: str) -> Separation:
    """Whether the colliding geoms of two bodies are apart in every configuration of the
    hinges between them: limited ones up to PAST_LIMIT beyond their limits, unlimited ones
    over a whole turn. One body must be an ancestor
    of the other or static (the arm's pairs all are)."""
    m, d = model, mujoco.MjData(model)
    b1, b2 = model.body(body1).id, model.body(body2).id
    up1, up2 = _ancestors(m, b1), _ancestors(m, b2)
    between = [j for j in range(m.njnt) if (m.jnt_bodyid[j] in up1) != (m.jnt_bodyid[j] in up2)]
    if any(m.jnt_bodyid[j] in up1 for j in between):
        if any(m.jnt_bodyid[j] in up2 for j in between):
            raise ValueError(f"{body1} and {body2} each move by hinges of their own; only a "
                             "body and its ancestor (or a static body) are supported")
        b1, b2 = b2, b1  # b2 is the one the hinges move
    if any(m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in between):
        raise ValueError(f"the joints between {body1} and {body2} must all be hinges")
    between.sort(key=lambda j: len(_ancestors(m, m.jnt_bodyid[j])))  # root to leaf
    fixed, moving = _colliding_geoms(m, b1), _colliding_geoms(m, b2)
    if not between or not fixed or not moving:
        raise ValueError(f"{body1} and {body2} have no hinge or no colliding geom between them")
    reach = _reach(m, d, between, moving)  # (len(moving), len(between))
    low = np.array([m.jnt_range[j][0] - PAST_LIMIT if m.jnt_limited[j] else -np.pi
                    for j in between])
    high = np.array([m.jnt_range[j][1] + PAST_LIMIT if m.jnt_limited[j] else np.pi
                     for j in between])
    adr = m.jnt_qposadr[between]
    margin = {(f, g): max(m.geom_margin[f], m.geom_margin[g]) + SLACK
              for f in fixed for g in moving}
    boxes = [((low + high) / 2, (high - low) / 2)]
    closest, seen = np.inf, 0
    while boxes:
        centre, half = boxes.pop()
        seen += 1
        if seen > MAX_BOXES:
            return Separation(False, closest, seen)
        d.qpos[:] = 0.0
        d.qpos[adr] = centre
        mujoco.mj_kinematics(m, d)
        travel = reach @ half  # per moving geom
        open_pair = False
        for (f, g), need in margin.items():
            dist = mujoco.mj_geomDistance(m, d, f, g, 10.0, None)
            closest = min(closest, dist)
            if dist <= need:
                return Separation(False, closest, seen)
            open_pair |= dist <= need + travel[moving.index(g)]
        if open_pair:
            k = int(np.argmax(reach.max(axis=0) * half))
            for side in (-1, 1):
                c, h = centre.copy(), half.copy()
                h[k] /= 2
                c[k] += side * h[k]
                boxes.append((c, h))
    return Separation(True, closest, seen)


def _ancestors(m: mujoco.MjModel, body: int) -> set[int]:
    out = set()
    while body != 0:
        out.add(body)
        body = m.body_parentid[body]
    return out


def _colliding_geoms(m: mujoco.MjModel, body: int) -> list[int]:
    return [g for g in range(m.ngeom) if m.geom_bodyid[g] == body
            and (m.geom_contype[g] | m.geom_conaffinity[g])]


def _reach(m: mujoco.MjModel, d: mujoco.MjData, hinges: list[int],
           geoms: list[int]) -> np.ndarray:
    """R[g, i]: the largest distance of geom g's points from hinge i's anchor in any
    configuration: the chain of fixed lengths anchor i → anchor i+1 → … → g's centre,
    plus g's bounding radius (measured in one configuration: the lengths do not change)."""
    d.qpos[:] = 0.0
    mujoco.mj_kinematics(m, d)
    anchors = [d.xanchor[j].copy() for j in hinges]
    out = np.zeros((len(geoms), len(hinges)))
    for row, g in enumerate(geoms):
        length = np.linalg.norm(d.geom_xpos[g] - anchors[-1]) + m.geom_rbound[g]
        for i in range(len(hinges) - 1, -1, -1):
            out[row, i] = length
            if i:
                length += np.linalg.norm(anchors[i] - anchors[i - 1])
    return out
