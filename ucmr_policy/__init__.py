"""ucmr: robot imitation from multimodal (image + audio) observation, on a simulated UR5.

Importing the package registers the gymnasium ids `ucmr_policy/PourWater-v0`,
`ucmr_policy/PourQuantitative-v0` and `ucmr_policy/PourSand-v0`, and the second paper's
`ucmr_policy/MetaWorld-v0` (`ucmr_policy.fewshot`, EC² and few-shot BC).
"""

import os

# Headless rendering must be chosen before mujoco is first imported (EGL works on CPU via Mesa).
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from ucmr_policy.envs import register_envs  # noqa: E402
from ucmr_policy.fewshot import register_metaworld_env  # noqa: E402

register_envs()
register_metaworld_env()

__version__ = "0.1.0"
