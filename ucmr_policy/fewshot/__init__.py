"""The second paper, EC² (emergent-language representations for few-shot behaviour cloning), and its
baselines, kept apart from UCMR's modules so each paper's code reads on its own.

Modules: `ec2` (frame encoder, speaker, listener, completion LM) and `ec2_train` (its two
pre-training stages), `r3m` and `bcz` (the baseline representations), `sentence` (the offline
sentence encoder that embeds instructions), `metaworld_env` (the MetaWorld tasks as gymnasium
envs), `lerobot_config` (their LeRobot env type, `ucmr_metaworld`) and `policies/fewshot_bc/` (the
few-shot BC policy type, `fewshot_bc`).

Layering: this package may import the UCMR core below it (constants, envs, encoders' interface,
factory and shared backbones); nothing in the core imports it (`tests/test_architecture.py`). The
encoders `ec2`, `r3m` and `bcz` register themselves with `make_encoder` when imported; the few-shot
policy imports them. This `__init__` stays light (gymnasium only) because `import ucmr_policy`
calls `register_metaworld_env`.
"""

from __future__ import annotations

import gymnasium as gym

from ucmr_policy.constants import ENV_NAMESPACE

METAWORLD_ENV_ID = f"{ENV_NAMESPACE}/MetaWorld-v0"  # any MetaWorld task: `task=` picks it (few-shot BC)


def register_metaworld_env() -> None:
    """Register the MetaWorld env once; metaworld itself is imported only when one is made."""
    if METAWORLD_ENV_ID not in gym.registry:
        gym.register(id=METAWORLD_ENV_ID, entry_point="ucmr_policy.fewshot.metaworld_env:MetaWorldEnv")
