"""Test setup: headless EGL rendering and no network, before anything imports mujoco or the Hub."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import ucmr_policy  # noqa: E402,F401  (registers the gym ids)
