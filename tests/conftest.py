"""Test setup: headless EGL rendering and no network, before anything imports mujoco or the Hub."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

import ucmr_policy  # noqa: E402,F401  (registers the gym ids)


@pytest.fixture(scope="module")
def one_torch_thread():
    """Tiny tensors run fastest on one thread, and a shared 2-core box slows multi-threaded OMP badly."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
