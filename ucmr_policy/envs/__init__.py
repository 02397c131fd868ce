"""The pouring simulator: scene, flow model, performers, tasks and scripted demonstrators."""

from __future__ import annotations

import gymnasium as gym

from ucmr_policy.constants import ENV_NAMESPACE, ENV_TASKS

ENV_IDS = {f"{ENV_NAMESPACE}/{name}": task for name, task in ENV_TASKS.items()}  # gymnasium id -> task
METAWORLD_ENV_ID = f"{ENV_NAMESPACE}/MetaWorld-v0"  # any MetaWorld task: `task=` picks it (few-shot BC)


def register_envs() -> None:
    """Register the three pour tasks and the MetaWorld env once; each env truncates itself."""
    for env_id, task in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="ucmr_policy.envs.pouring_env:PouringEnv", kwargs={"task": task})
    if METAWORLD_ENV_ID not in gym.registry:  # metaworld itself is imported only when one is made
        gym.register(id=METAWORLD_ENV_ID, entry_point="ucmr_policy.envs.metaworld_env:MetaWorldEnv")
