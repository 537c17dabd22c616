"""Shared fixtures. Off-screen rendering defaults to EGL (Mesa on the CPU here)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
