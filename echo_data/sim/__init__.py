"""Robosuite wrist-camera tasks with scripted keystep demonstrations.

Importing this package selects headless EGL rendering for MuJoCo unless the user already chose a backend
(robosuite and mujoco read MUJOCO_GL once, at their own import).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

DEFAULT_MAX_FRAMES = 400  # a demo's step budget: 20 s at 20 Hz; every scripted plan finishes well within it
