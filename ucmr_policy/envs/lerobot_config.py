"""LeRobot env plugin: `lerobot-eval --env.type=ucmr --env.task=PourWater-v0 ...` (the MetaWorld tasks
of few-shot BC, `--env.type=ucmr_metaworld`, are in `ucmr_policy.fewshot.lerobot_config`).

LeRobot hands the env (B, action_dim) float actions, so the paper's six macro actions travel as
a one-hot Box (`discrete_onehot`); the env takes the argmax.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from ucmr_policy.constants import (
    ACTION_KEY,
    AUDIO_KEY,
    CONTINUOUS_ACTION_DIM,
    DEFAULT_CUP,
    DEFAULT_IMAGE_SIZE,
    DEFAULT_SAMPLE_RATE,
    ENV_NAMESPACE,
    ENV_TASKS,
    FPS,
    IMAGE_KEY,
    MACRO_DURATION_S,
    N_MACRO_ACTIONS,
    OBS_AGENT_POS,
    OBS_AUDIO,
    OBS_PIXELS,
    STATE_DIM,
    STATE_KEY,
    window_samples,
)

TASK_IDS = tuple(ENV_TASKS)


@EnvConfig.register_subclass("ucmr")
@dataclass
class UCMRPourEnvConfig(EnvConfig):
    task: str | None = "PourWater-v0"
    fps: int = round(1 / MACRO_DURATION_S)  # env steps per second: one macro action each (discrete mode)
    performer: str = "robot"
    cup: str = DEFAULT_CUP
    image_size: int = DEFAULT_IMAGE_SIZE
    sample_rate: int = DEFAULT_SAMPLE_RATE
    action_mode: str = "discrete_onehot"
    episode_length: int | None = None
    target_fraction: float | None = None  # PourQuantitative-v0: the cup fraction to pour (None: the task's)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION_KEY: ACTION_KEY,
            OBS_PIXELS: IMAGE_KEY,
            OBS_AGENT_POS: STATE_KEY,
            OBS_AUDIO: AUDIO_KEY,
        }
    )

    def __post_init__(self) -> None:
        if self.task not in TASK_IDS:
            raise ValueError(f"env.task must be one of {TASK_IDS}, got {self.task!r}")
        if self.action_mode not in ("discrete_onehot", "continuous"):
            raise ValueError(
                "env.action_mode must be discrete_onehot or continuous "
                f"(LeRobot needs a Box action), got {self.action_mode!r}"
            )
        if self.action_mode == "continuous":
            self.fps = FPS
        action_dim = N_MACRO_ACTIONS if self.action_mode == "discrete_onehot" else CONTINUOUS_ACTION_DIM
        self.features = {
            ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,)),
            OBS_PIXELS: PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3)),
            OBS_AGENT_POS: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
            OBS_AUDIO: PolicyFeature(type=FeatureType.STATE, shape=(window_samples(self.sample_rate),)),
        }

    @property
    def package_name(self) -> str:
        return "ucmr_policy"

    @property
    def gym_id(self) -> str:
        return f"{ENV_NAMESPACE}/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "performer": self.performer,
            "cup": self.cup,
            "image_size": self.image_size,
            "sample_rate": self.sample_rate,
            "action_mode": self.action_mode,
            "render_mode": "rgb_array",
            "max_episode_steps": self.episode_length,
            **({} if self.target_fraction is None else {"target_fraction": self.target_fraction}),
        }
