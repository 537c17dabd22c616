"""The MuJoCo tabletop scene: Fetch arm, red tool, table, green goal balls, camera."""

from training.scene.builder import (
    CAMERA_NAME,
    TOOL_TIP_SITE,
    SceneIndex,
    build_model,
    build_padded_model,
    build_spec,
)

__all__ = ["CAMERA_NAME", "TOOL_TIP_SITE", "SceneIndex", "build_model", "build_padded_model",
           "build_spec"]
