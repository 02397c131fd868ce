"""LeRobot env plugin for the MetaWorld tasks of few-shot BC:
`lerobot-eval --env.type=ucmr_metaworld --env.task=drawer-open-v3 ...`.

`package_name` is `ucmr_policy`: LeRobot imports it when the gymnasium id is not yet registered, and
importing it registers `METAWORLD_ENV_ID`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from ucmr_policy.constants import (
    ACTION_KEY,
    IMAGE_KEY,
    METAWORLD_FPS,
    METAWORLD_STATE_DIM,
    OBS_AGENT_POS,
    OBS_PIXELS,
    STATE_KEY,
)
from ucmr_policy.fewshot import METAWORLD_ENV_ID


@EnvConfig.register_subclass("ucmr_metaworld")
@dataclass
class MetaWorldFewShotEnvConfig(EnvConfig):
    """A MetaWorld task as the few-shot BC policy sees it (`ucmr_policy.fewshot.metaworld_env`). lerobot-eval
    counts an episode whose any step succeeds; `ucmr-ec2` scores the final step, as R3M does."""

    task: str | None = "drawer-open-v3"
    fps: int = METAWORLD_FPS
    image_size: int = 64
    camera: str = "corner"
    horizon: int = 500  # EC² appendix C; use the demos' horizon
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION_KEY: ACTION_KEY, OBS_PIXELS: IMAGE_KEY, OBS_AGENT_POS: STATE_KEY}
    )

    def __post_init__(self) -> None:
        self.features = {
            ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
            OBS_PIXELS: PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3)),
            OBS_AGENT_POS: PolicyFeature(type=FeatureType.STATE, shape=(METAWORLD_STATE_DIM,)),
        }

    @property
    def package_name(self) -> str:
        return "ucmr_policy"

    @property
    def gym_id(self) -> str:
        return METAWORLD_ENV_ID

    @property
    def gym_kwargs(self) -> dict:
        return {"task": self.task, "image_size": self.image_size, "camera": self.camera, "horizon": self.horizon,
                "max_episode_steps": self.horizon}  # fmt: skip
