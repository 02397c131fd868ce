"""The UCMR policy: an image encoder, a PPO actor over the six macro actions, and a critic.

`select_action(batch)` maps a LeRobot observation batch to one-hot macro actions (B, 6): what the env
plugin (`--env.type=ucmr`, `discrete_onehot`) takes. Training (PPO + Self-BC) lives in
`ucmr_policy.rl` and works on `observe()` of the images, computed once per observation: the frozen
encoder's features, or, for a policy that trains its encoder end to end (`train_encoder`, the
paper's simple-CNN baseline), the pixels, which the actor and critic encode with their shared
encoder. With `actor_inputs` "features+clock+state" the features are followed by the elapsed fraction
of the episode and the joint positions (`observe(images, state, elapsed)`); `select_action` counts
its own calls since `reset()` for the clock, as LeRobot's rollout resets a policy at each episode's
start. `forward` is the behavioural-cloning cross-entropy on one-hot actions, what `lerobot-train`
can optimise offline.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import nn
from torch.distributions import Categorical

from ucmr_policy.constants import ACTION_KEY
from ucmr_policy.encoders import make_encoder
from ucmr_policy.policies.ucmr.configuration_ucmr import UCMRConfig
from ucmr_policy.policies.ucmr.processor_ucmr import make_ucmr_pre_post_processors
from ucmr_policy.rl.ppo import clocked, layer_init


def mlp(in_dim: int, hidden: list[int], out_dim: int, head_std: float) -> nn.Sequential:
    """Tanh MLP with CleanRL's orthogonal init (head gain 0.01 for the actor, 1.0 for the critic)."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [layer_init(nn.Linear(in_dim, h)), nn.Tanh()]
        in_dim = h
    layers.append(layer_init(nn.Linear(in_dim, out_dim), std=head_std))
    return nn.Sequential(*layers)


class FeatureStandardizer(nn.Module):
    """(x - mean) / std with fixed buffers: the encoder's features vary little around a large offset,
    which would saturate the actor's tanh units. Identity until `set_stats`; saved with the weights."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def set_stats(self, features: torch.Tensor) -> None:
        self.mean.copy_(features.mean(0))
        self.std.copy_(features.std(0).clamp_min(1e-3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class PixelFeatures(nn.Module):
    """Flattened pixels (B, 3 * H * W) -> encoder features, for a policy that trains its encoder end to
    end: its PPO and Self-BC batches then hold the frames themselves, so the gradient reaches the encoder."""

    def __init__(self, encoder: nn.Module, image_shape: tuple[int, int, int]):
        super().__init__()
        self.encoder, self.image_shape = encoder, tuple(image_shape)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        images = pixels.reshape(len(pixels), *self.image_shape).round().clamp(0, 255).to(torch.uint8)
        return self.encoder(images)


class TimeAwareCritic(nn.Module):
    """V(features, elapsed fraction of the episode): in a 10-step episode the same picture (the
    container upright over the table) comes at the start and at the end, with very different rewards
    still to come, so the value needs the time (Pardo et al. 2018, "Time limits in RL"). The paper's
    actor acts on the image alone (`actor_inputs` "features")."""

    def __init__(
        self, standardizer: FeatureStandardizer, dim: int, hidden: list[int], pixels: PixelFeatures | None = None
    ):
        super().__init__()
        self.standardizer = standardizer
        self.head = mlp(dim + 1, hidden, 1, head_std=1.0)
        if pixels is not None:  # end to end: the inputs are pixels, encoded here (the actor's encoder)
            self.pixels = pixels

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(B, D + 1) `clocked` features (or pixels, end to end) -> (B, 1)."""
        features, elapsed = inputs[:, :-1], inputs[:, -1:]
        if hasattr(self, "pixels"):
            features = self.pixels(features)
        return self.head(torch.cat([self.standardizer(features), elapsed], -1))


class UCMRPolicy(PreTrainedPolicy):
    config_class = UCMRConfig
    name = "ucmr"

    def __init__(self, config: UCMRConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.encoder = make_encoder(config.encoder_type, **config.encoder_kwargs())
        self.encoder.requires_grad_(config.train_encoder)
        self.encoder.eval()
        if self.encoder.feature_dim != config.encoder_feature_dim:
            raise ValueError(
                f"encoder gives {self.encoder.feature_dim}-d features, config says {config.encoder_feature_dim}"
            )
        dim = config.actor_input_dim
        # One standardiser in front of both heads (shared, so the actor and critic see the same inputs).
        self.standardizer = FeatureStandardizer(dim)
        head = mlp(dim, config.hidden_dims, config.n_actions, head_std=0.01)
        if config.train_encoder:  # the actor and critic share the encoder as their trunk (CleanRL's Atari PPO)
            pixels = PixelFeatures(self.encoder, config.image_shape())
            self.actor = nn.Sequential(pixels, self.standardizer, head)
            self.critic = TimeAwareCritic(self.standardizer, dim, config.hidden_dims, pixels)
        else:
            self.actor = nn.Sequential(self.standardizer, head)
            self.critic = TimeAwareCritic(self.standardizer, dim, config.hidden_dims)
        self._steps_since_reset = 0  # select_action's clock

    def train(self, mode: bool = True):
        super().train(mode)
        if not self.config.train_encoder:
            self.encoder.eval()  # frozen: its BatchNorm statistics never move
        return self

    def load_encoder_weights(self, encoder: nn.Module) -> None:
        """Copy a trained encoder's weights in (architectures must match: one clear error if not)."""
        missing, unexpected = self.encoder.load_state_dict(encoder.state_dict(), strict=False)
        if missing or unexpected:
            raise ValueError(
                f"encoder weights do not fit the policy's {self.config.encoder_type} encoder: "
                f"missing {missing[:5]}, unexpected {unexpected[:5]}"
            )

    def save_folder(self, directory: str | Path) -> None:
        """A complete LeRobot pretrained-policy folder: config, weights and the two processors."""
        self.save_pretrained(directory)
        pre, post = make_ucmr_pre_post_processors(self.config)
        pre.save_pretrained(directory)
        post.save_pretrained(directory)

    def set_feature_stats(self, features: torch.Tensor) -> None:
        """Standardise the heads' inputs with the mean / std of these (robot) features."""
        self.standardizer.set_stats(features)

    def get_optim_params(self):
        """The actor's and critic's parameters, each once (end to end they share the encoder)."""
        unique = {id(p): p for p in [*self.actor.parameters(), *self.critic.parameters()]}
        return list(unique.values())

    def reset(self) -> None:
        """A new episode: the clock of `select_action` starts again (the rest is reactive)."""
        self._steps_since_reset = 0

    @property
    def input_dim(self) -> int:
        """Width of what `observe` returns: features [+ clock + joints], or (end to end) the pixels."""
        if self.config.train_encoder:
            return math.prod(self.config.image_shape())
        return self.config.actor_input_dim

    @torch.no_grad()
    def features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 or [0, 1] float images -> (B, D) frozen encoder features."""
        return self.encoder(images.to(next(self.actor.parameters()).device))

    @torch.no_grad()
    def observe(
        self, images: torch.Tensor, state: torch.Tensor | None = None, elapsed: torch.Tensor | None = None
    ) -> torch.Tensor:
        """What the actor and critic take: the frozen encoder's features of the (B, 3, H, W) images, or
        (end to end) the flattened pixels, which they encode themselves so that PPO's gradient reaches
        the encoder; with the clock and state, the features then the (B,) elapsed fractions of the
        episode and the (B, S) joints. `state` and `elapsed` are ignored by the paper's actor."""
        device = next(self.actor.parameters()).device
        if self.config.train_encoder:
            return images.to(device).reshape(len(images), -1).float()
        features = self.features(images)
        if not self.config.uses_state:
            return features
        if state is None or elapsed is None:
            raise ValueError(
                f"actor_inputs {self.config.actor_inputs!r}: observe needs the joints ({self.config.state_key}) "
                "and the elapsed episode fraction beside the images"
            )
        state = torch.as_tensor(state, dtype=features.dtype, device=device).reshape(len(features), -1)
        if state.shape[1] != self.config.state_dim:
            raise ValueError(f"the state has {state.shape[1]} values, the policy takes {self.config.state_dim}")
        clock = torch.as_tensor(elapsed, dtype=features.dtype, device=device).reshape(-1, 1).expand(len(features), 1)
        return torch.cat([features, clock, state], -1)

    def encoder_part(self, observed: torch.Tensor) -> torch.Tensor:
        """The encoder's features inside what `observe` returned (the reward's and GAIfO's view)."""
        if self.config.train_encoder:
            raise ValueError("an end-to-end policy observes pixels: its reward sees through a frozen encoder")
        return observed[:, : self.config.encoder_feature_dim]

    def _observe_batch(self, batch: dict[str, torch.Tensor], elapsed: torch.Tensor | float) -> torch.Tensor:
        images = batch[self.config.image_key]
        if not self.config.uses_state:
            return self.observe(images)
        if self.config.state_key not in batch:
            raise ValueError(f"actor_inputs {self.config.actor_inputs!r} needs {self.config.state_key!r} in the batch")
        return self.observe(images, batch[self.config.state_key], elapsed)

    def distribution(self, features: torch.Tensor) -> Categorical:
        return Categorical(logits=self.actor(features))

    def value(self, features: torch.Tensor, elapsed: torch.Tensor) -> torch.Tensor:
        """V of (B, D) features at (B,) elapsed fractions of the episode (step / max_steps)."""
        return self.critic(clocked(features, elapsed)).squeeze(-1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        elapsed = self._steps_since_reset / self.config.clock_steps
        dist = self.distribution(self._observe_batch(batch, elapsed))
        self._steps_since_reset += 1
        index = dist.probs.argmax(-1) if self.config.deterministic else dist.sample()
        return F.one_hot(index, self.config.n_actions).float()

    def predict_action_chunk(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        return self.select_action(batch)[:, None]

    def forward(self, batch: dict[str, torch.Tensor], reduction: str = "mean"):
        """Behavioural cloning: cross-entropy of the actor against the one-hot `action` of each frame (with
        the clock, a frame's macro step is its `frame_index`, as in a dataset of macro-action episodes)."""
        elapsed = None
        if self.config.uses_state:
            if "frame_index" not in batch:
                raise ValueError(f"actor_inputs {self.config.actor_inputs!r}: the batch needs frame_index (the clock)")
            elapsed = batch["frame_index"].float() / self.config.clock_steps
        logits = self.actor(self._observe_batch(batch, elapsed))
        target = batch[ACTION_KEY].reshape(len(logits), -1).argmax(-1)
        loss = F.cross_entropy(logits, target, reduction="none")
        if reduction == "none":
            return loss, {"bc_loss": float(loss.mean())}
        return loss.mean(), {"bc_loss": float(loss.mean())}
