"""Robosuite wrist-camera tasks with scripted keystep demonstrations.

Importing this package selects headless EGL rendering for MuJoCo unless the user already chose a backend
(robosuite and mujoco read MUJOCO_GL once, at their own import), and points glfw at the library its wheel ships.
"""
from __future__ import annotations

import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")


def _name_glfw_library() -> None:
    """robosuite imports mujoco.viewer, hence glfw, which otherwise starts a Python process per candidate library to
    read its version. That process shares our stderr: when a generate worker is stopped while it imports, the
    process loses its pipe and prints a traceback. PYGLFW_LIBRARY makes glfw load the named library directly; only
    with headless rendering, where glfw is imported but never opens a window (so X11 or Wayland does not matter)."""
    if os.environ["MUJOCO_GL"] == "glfw" or "PYGLFW_LIBRARY" in os.environ:
        return
    spec = importlib.util.find_spec("glfw")
    if spec is None or not spec.submodule_search_locations:
        return
    bundled = os.path.join(spec.submodule_search_locations[0], "x11", "libglfw.so")
    if os.path.isfile(bundled):
        os.environ["PYGLFW_LIBRARY"] = bundled


_name_glfw_library()

DEFAULT_MAX_FRAMES = 400  # a demo's step budget: 20 s at 20 Hz; every scripted plan finishes well within it
