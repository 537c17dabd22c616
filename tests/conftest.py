"""Shared fixtures. Off-screen rendering defaults to EGL (Mesa on the CPU here)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from server_fixtures import clips_root, database_url, live, settings, study_id  # noqa: E402,F401
