"""Configuration of the UCMR policy: which frozen encoder it looks through, and the actor / critic shapes.

The saved `config.json` holds the encoder's architecture and `model.safetensors` its weights next to
the actor's and the critic's, so a saved policy acts from a raw observation with nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.optim.optimizers import AdamConfig

from ucmr_policy.constants import (
    ACTION_KEY,
    ACTOR_INPUTS,
    ENCODER_FEATURE_DIM,
    EPISODE_MACRO_STEPS,
    IMAGE_KEY,
    N_MACRO_ACTIONS,
    STATE_DIM,
    STATE_KEY,
)


@PreTrainedConfig.register_subclass("ucmr")
@dataclass
class UCMRConfig(PreTrainedConfig):
    # The frozen image encoder (a `make_encoder` name and the architecture of its saved weights).
    encoder_type: str = "ucmr"
    encoder_backbone: str = "resnet50"  # paper §4.1.1
    encoder_image_size: int = 244  # paper §4.1.1
    encoder_feature_dim: int = ENCODER_FEATURE_DIM  # paper §4.1.3: the actor's input is 512-d
    encoder_proj_dim: int = 2048
    encoder_pred_dim: int = 512
    encoder_source: str | None = None  # where the encoder weights came from (provenance only)
    # End to end: the encoder trains with the actor and critic (the paper's simple-CNN baseline);
    # otherwise it is frozen.
    train_encoder: bool = False
    # Actor [512x256] -> [256x64] -> [64x6] (paper §4.1.3); the critic has the same trunk and one output.
    hidden_dims: list[int] = field(default_factory=lambda: [256, 64])
    n_actions: int = N_MACRO_ACTIONS
    deterministic: bool = True  # select_action: the most likely action (evaluation); False samples
    image_key: str = IMAGE_KEY
    # "features" (paper §4.1.3: the image's features only) or "features+clock+state": the features, the
    # elapsed fraction of the episode (step / clock_steps) and the joints (`state_key`). A 10-step pour
    # needs "tilt three or four times, then untilt", and before / after the pour can look alike.
    actor_inputs: str = "features"
    clock_steps: int = EPISODE_MACRO_STEPS  # the episode length the clock counts against
    state_key: str = STATE_KEY
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,  # the encoder normalises its own input
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,  # one-hot macro actions
        }
    )
    # The BC loss `forward` offers lerobot-train (Adam, as the paper's RL optimiser).
    optimizer_lr: float = 1e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        problems = []
        if self.encoder_image_size < 16:
            problems.append(f"encoder_image_size must be >= 16, got {self.encoder_image_size}")
        if self.encoder_feature_dim < 1:
            problems.append(f"encoder_feature_dim must be >= 1, got {self.encoder_feature_dim}")
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            problems.append(f"hidden_dims must be positive sizes, got {self.hidden_dims}")
        if self.n_actions < 2:
            problems.append(f"n_actions must be >= 2, got {self.n_actions}")
        if self.actor_inputs not in ACTOR_INPUTS:
            problems.append(f"actor_inputs must be one of {ACTOR_INPUTS}, got {self.actor_inputs!r}")
        elif self.uses_state and self.train_encoder:
            problems.append("actor_inputs with the clock and state needs a frozen encoder (train_encoder false)")
        if self.clock_steps < 1:
            problems.append(f"clock_steps must be >= 1, got {self.clock_steps}")
        if problems:
            raise ValueError("invalid UCMRConfig: " + "; ".join(problems))

    @property
    def uses_state(self) -> bool:
        """Whether the actor takes the clock and the joints beside the image features."""
        return self.actor_inputs == "features+clock+state"

    @property
    def state_dim(self) -> int:
        if self.input_features and self.state_key in self.input_features:
            return int(self.input_features[self.state_key].shape[0])
        return STATE_DIM

    @property
    def actor_input_dim(self) -> int:
        """Width of what `UCMRPolicy.observe` returns for a frozen encoder: features [+ clock + joints]."""
        return self.encoder_feature_dim + (1 + self.state_dim if self.uses_state else 0)

    def encoder_kwargs(self) -> dict:
        """Keyword arguments of `make_encoder(encoder_type, ...)` that rebuild the encoder's architecture."""
        if self.encoder_type == "ucmr":
            return {
                "backbone": self.encoder_backbone,
                "image_size": self.encoder_image_size,
                "feature_dim": self.encoder_feature_dim,
                "proj_dim": self.encoder_proj_dim,
                "pred_dim": self.encoder_pred_dim,
            }
        return {"image_size": self.encoder_image_size, "feature_dim": self.encoder_feature_dim}

    def image_shape(self) -> tuple[int, int, int]:
        """(C, H, W) of the camera frames the policy is given (its input feature)."""
        if not self.input_features or self.image_key not in self.input_features:
            raise ValueError(f"the policy's input features name no {self.image_key!r}: call default_features")
        return tuple(self.input_features[self.image_key].shape)

    def validate_features(self) -> None:
        if self.input_features and self.image_key not in self.input_features:
            raise ValueError(
                f"the UCMR policy needs the image feature {self.image_key!r}; got {list(self.input_features)}"
            )
        if self.input_features and self.uses_state and self.state_key not in self.input_features:
            raise ValueError(
                f"actor_inputs {self.actor_inputs!r} needs the state feature {self.state_key!r}; "
                f"got {list(self.input_features)}"
            )
        if self.output_features:
            action = self.output_features.get(ACTION_KEY)
            if action is None or tuple(action.shape) != (self.n_actions,):
                raise ValueError(
                    f"the UCMR policy outputs a one-hot {ACTION_KEY!r} of shape ({self.n_actions},); "
                    f"got {self.output_features}"
                )

    def default_features(self, image_shape: tuple[int, int, int]) -> None:
        """Fill input/output features for an env whose camera gives (C, H, W) images (when not set by LeRobot)."""
        self.input_features = {self.image_key: PolicyFeature(type=FeatureType.VISUAL, shape=tuple(image_shape))}
        if self.uses_state:
            self.input_features[self.state_key] = PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))
        self.output_features = {ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(self.n_actions,))}

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr)

    def get_scheduler_preset(self):
        return None

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
