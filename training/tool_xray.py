"""The tool seen through the arm: the parts of the red tool that something hides are drawn
over it, half see-through (RenderConfig.hidden_tool_opacity).

Why: on a reach that ends with the wrist between the camera and the goal, the gripper hid
the whole tool in the motion's last frames, the moment a watcher most needs to see where it
points. A lower camera and a thicker tool (RenderConfig) made that rarer, not rare enough,
and a see-through gripper washed the red out to pink behind two layers of arm. The tool is
a cylinder ending in a cone, a convex solid, so its image is the convex hull of its two end
rings and its tip projected by the participant camera: exact, and about a millisecond a
frame, where a second render pass of the tool alone cost 13 ms (half a frame's rendering).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull

from training.video import Camera

#: A pixel shows the tool when its red exceeds its green and its blue by more than this
#: (of 255). Only the tool is red in the scene (training/scene/builder.py recolours the
#: rest): lit, it is about 200 over them; the white, grey and blue parts of the arm, the
#: table and the green balls never come within 60 of red (tests/test_view.py).
TOOL_RED_MARGIN = 60

#: Points on each end ring of the tool's shaft: the hull of 24 is within 0.9 % of the
#: circle's radius.
_RING_POINTS = 24


def tool_red(frame: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Which pixels of an RGB frame (H, W, 3) show the tool (see TOOL_RED_MARGIN)."""
    rgb = frame.astype(np.int16)
    return rgb[..., 0] - np.maximum(rgb[..., 1], rgb[..., 2]) > TOOL_RED_MARGIN


def silhouette(points_px: NDArray[np.float64], width: int,
               height: int) -> tuple[tuple[slice, slice], NDArray[np.bool_]]:
    """The pixels of a width x height frame whose centres lie inside the convex hull of
    `points_px` (N, 2; pixel (i, j) covers [i, i+1) x [j, j+1), so its centre is
    (i + 0.5, j + 0.5)): the window of the frame around the hull (its rows and columns)
    and the mask within it (empty when the hull is off screen). A window, not a whole-frame
    mask: the tool covers a few hundred of the frame's 300,000 pixels."""
    lo = np.maximum(np.floor(points_px.min(axis=0)).astype(int), 0)
    hi = np.minimum(np.ceil(points_px.max(axis=0)).astype(int), [width, height])
    window = (slice(lo[1], max(hi[1], lo[1])), slice(lo[0], max(hi[0], lo[0])))
    if np.any(hi <= lo):
        return window, np.zeros((0, 0), bool)
    u, v = np.meshgrid(np.arange(lo[0], hi[0]) + 0.5, np.arange(lo[1], hi[1]) + 0.5)
    equations = ConvexHull(points_px).equations  # normal . x + offset <= 0 inside
    inside = np.all(u[..., None] * equations[:, 0] + v[..., None] * equations[:, 1]
                    + equations[:, 2] <= 1e-9, axis=-1)
    return window, inside


def overlay(pixels: NDArray[np.uint8], where: NDArray[np.bool_], colour: NDArray[np.float64],
            opacity: float) -> None:
    """Lays `colour` (RGB, 0-255) over `pixels` (..., 3) `where` at `opacity`, in place."""
    pixels[where] = np.round(opacity * colour + (1 - opacity) * pixels[where]).astype(np.uint8)


class ToolXray:
    """Draws the hidden parts of the tool of one compiled participant model."""

    def __init__(self, model, opacity: float):
        from training.scene import TOOL_TIP_SITE

        self.opacity = opacity
        self.shaft = model.geom("tool").id
        self.tip = model.site(TOOL_TIP_SITE).id
        self.radius, self.half_length = model.geom_size[self.shaft][:2]
        self.colour = 255 * model.mat_rgba[model.geom_matid[self.shaft], :3]
        angles = np.linspace(0, 2 * np.pi, _RING_POINTS, endpoint=False)
        self._ring = self.radius * np.column_stack([np.cos(angles), np.sin(angles),
                                                    np.zeros_like(angles)])

    def outline(self, data) -> NDArray[np.float64]:
        """The tool's hull points in the world (2 x 24 ring points and the tip) at `data`'s
        pose (after kinematics): its shaft's end rings (the cylinder's axis is its frame's
        z) and the tip of its cone."""
        centre = data.geom_xpos[self.shaft]
        frame = data.geom_xmat[self.shaft].reshape(3, 3)
        ring = self._ring @ frame.T
        axis = self.half_length * frame[:, 2]
        return np.vstack([centre + axis + ring, centre - axis + ring, data.site_xpos[self.tip]])

    def apply(self, frame: NDArray[np.uint8], data, camera: Camera) -> NDArray[np.uint8]:
        """`frame` with the tool drawn over whatever hides it: its silhouette's pixels that
        do not already show its red. In place (a renderer returns a new frame each time)."""
        if self.opacity == 0:
            return frame
        window, shape = silhouette(camera.project(self.outline(data)), frame.shape[1],
                                   frame.shape[0])
        pixels = frame[window]
        overlay(pixels, shape & ~tool_red(pixels), self.colour, self.opacity)
        return frame
