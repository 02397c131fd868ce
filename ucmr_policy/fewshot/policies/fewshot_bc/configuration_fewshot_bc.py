"""Configuration of the few-shot BC policy: which representation it looks through, its instruction,
and the head (EC² appendix A.3 and R3M's protocol: BatchNorm -> MLP [256, 256] -> action).

The saved `config.json` holds the representation's architecture (`representation_config`) and
`model.safetensors` its weights beside the head's and the instruction's, so a saved policy acts from
a raw observation with nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.optim.optimizers import AdamConfig

from ucmr_policy.constants import ACTION_KEY, IMAGE_KEY, STATE_KEY

# "ec2": the EC² language model's embodied representation of the current and past frames, prompted
# by the instruction; the others: a frozen image encoder's features of the current frame (by its
# `make_encoder` name), beside a one-layer instruction representation; "bcz": BC-Z's FiLM ResNet
# conditioned on the instruction's task embedding.
REPRESENTATIONS = ("ec2", "bcz", "r3m", "ucmr", "resnet50", "simple_cnn")
PROMPT_KINDS = ("language", "video")


@PreTrainedConfig.register_subclass("fewshot_bc")
@dataclass
class FewShotBCConfig(PreTrainedConfig):
    representation: str = "ec2"
    representation_config: dict = field(default_factory=dict)  # the architecture's config fields
    # A saved EC2Model / encoder directory: read when `representation_config` is empty (a new policy,
    # e.g. from lerobot-train), which it then fills; a saved policy carries the weights itself.
    representation_path: str | None = None
    prompt_kind: str = "language"  # the instruction: a sentence, or a demonstration video
    instruction: str = ""  # the sentence; a new language-prompted policy embeds it (then saved with the weights)
    language_dim: int = 384  # the sentence encoder's width
    history: int = 1  # frames the representation reads (A.3: the current state and 9 past; set by ec2)
    instruction_dim: int = 64  # the non-EC² instruction representation's width
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256])  # A.3
    image_key: str = IMAGE_KEY
    state_key: str = STATE_KEY
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,  # the representation normalises its own input
            "STATE": NormalizationMode.IDENTITY,  # the head's BatchNorm standardises proprioception
            "ACTION": NormalizationMode.IDENTITY,  # continuous actions in [-1, 1]
        }
    )
    optimizer_lr: float = 1e-3  # A.3

    def __post_init__(self) -> None:
        super().__post_init__()
        problems = []
        if self.representation not in REPRESENTATIONS:
            problems.append(f"representation must be one of {REPRESENTATIONS}, got {self.representation!r}")
        if self.prompt_kind not in PROMPT_KINDS:
            problems.append(f"prompt_kind must be one of {PROMPT_KINDS}, got {self.prompt_kind!r}")
        if self.history < 1:
            problems.append(f"history must be >= 1, got {self.history}")
        if self.representation != "ec2" and self.history != 1:
            problems.append(f"only the ec2 representation reads past frames; history must be 1, got {self.history}")
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            problems.append(f"hidden_dims must be positive sizes, got {self.hidden_dims}")
        if self.language_dim < 1 or self.instruction_dim < 1:
            problems.append("language_dim and instruction_dim must be >= 1")
        if problems:
            raise ValueError("invalid FewShotBCConfig: " + "; ".join(problems))

    def validate_features(self) -> None:
        missing = [k for k in (self.image_key, self.state_key) if k not in (self.input_features or {})]
        if missing:
            raise ValueError(f"the few-shot BC policy needs {missing}; got {list(self.input_features or {})}")
        if ACTION_KEY not in (self.output_features or {}):
            raise ValueError(f"the few-shot BC policy outputs {ACTION_KEY!r}; got {list(self.output_features or {})}")

    def default_features(self, image_shape: tuple[int, int, int], state_dim: int, action_dim: int) -> None:
        """Fill input/output features (when LeRobot does not, e.g. outside lerobot-train)."""
        self.input_features = {
            self.image_key: PolicyFeature(type=FeatureType.VISUAL, shape=tuple(image_shape)),
            self.state_key: PolicyFeature(type=FeatureType.STATE, shape=(state_dim,)),
        }
        self.output_features = {ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))}

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr)

    def get_scheduler_preset(self):
        return None

    @property
    def observation_delta_indices(self) -> list[int] | None:
        return list(range(1 - self.history, 1)) if self.history > 1 else None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
