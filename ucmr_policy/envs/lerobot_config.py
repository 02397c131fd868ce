"""LeRobot env plugin: `lerobot-eval --env.type=ucmr --env.task=PourWater-v0 ...`.

LeRobot hands the env (B, action_dim) float actions, so the paper's six macro actions travel as
a one-hot Box (`discrete_onehot`); the env takes the argmax.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from ucmr_policy.envs import ENV_IDS
from ucmr_policy.envs.pouring_env import JOINT_OBS_DIM, MACRO_ACTIONS, TICK_S

TASK_IDS = tuple(env_id.split("/", 1)[1] for env_id in ENV_IDS)


@EnvConfig.register_subclass("ucmr")
@dataclass
class UCMRPourEnvConfig(EnvConfig):
    task: str | None = "PourWater-v0"
    fps: int = 1  # one macro action per second (discrete mode)
    performer: str = "robot"
    cup: str = "white_200ml"
    image_size: int = 96
    sample_rate: int = 48_000
    action_mode: str = "discrete_onehot"
    episode_length: int | None = None
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            "action": "action",
            "pixels": "observation.image",
            "agent_pos": "observation.state",
            "audio": "observation.audio",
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
            self.fps = int(round(1 / TICK_S))
        window = int(round(TICK_S * self.sample_rate))
        action_dim = len(MACRO_ACTIONS) if self.action_mode == "discrete_onehot" else 4
        self.features = {
            "action": PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,)),
            "pixels": PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(JOINT_OBS_DIM,)),
            "audio": PolicyFeature(type=FeatureType.STATE, shape=(window,)),
        }

    @property
    def package_name(self) -> str:
        return "ucmr_policy"

    @property
    def gym_id(self) -> str:
        return f"ucmr_policy/{self.task}"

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
        }
