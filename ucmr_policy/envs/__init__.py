"""The pouring simulator: scene, flow model, performers, tasks and scripted demonstrators."""

from __future__ import annotations

import gymnasium as gym

from ucmr_policy.constants import ENV_NAMESPACE, ENV_TASKS

ENV_IDS = {f"{ENV_NAMESPACE}/{name}": task for name, task in ENV_TASKS.items()}  # gymnasium id -> task


def register_envs() -> None:
    """Register the three pour tasks once; each env truncates itself (the MetaWorld env: `ucmr_policy.fewshot`)."""
    for env_id, task in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="ucmr_policy.envs.pouring_env:PouringEnv", kwargs={"task": task})
