"""GAIfO (Torabi, Warnell & Stone 2018): a learned reward from state-only expert transitions.

    D(s, s') = sigmoid(MLP([phi(s), phi(s')]))   the probability that a transition is the expert's
    loss     = BCE(D(expert pairs), 1) + BCE(D(agent pairs), 0)
    reward   = -log(1 - D(s, s')) = softplus(logit)   (GAIL's form in the `imitation` library)

Protocol. The expert is the successful human demonstrations (their outcome, never the simulator's
volumes): `expert_pairs` cuts each demo's frame features into every (frame t, frame t + L/K) pair,
one robot macro step apart in the demo's own progress (the alignment the multimodal reward uses), so
a 10-step robot episode and a 170-frame demo make transitions of the same span. phi is the frozen
encoder's features. After each rollout the learner calls `update(agent_pairs)` for a few
discriminator steps (Adam, BCE), then `reward(before, after)` scores transitions. The reward is
positive and grows as the agent's transitions look like the expert's; it never reads the
simulator's truth. The ~40 lines are written here because `imitation` pins gymnasium 0.29.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class GAIfOConfig:
    hidden_dims: list[int] = field(default_factory=lambda: [32, 32])  # imitation's BasicRewardNet
    lr: float = 1e-3
    updates_per_iteration: int = 2  # discriminator steps per PPO iteration (imitation's default)
    batch_size: int = 128  # expert and agent pairs per discriminator step, each
    episode_steps: int = 10

    def problems(self) -> list[str]:
        out = []
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            out.append(f"gaifo.hidden_dims must be positive sizes, got {self.hidden_dims}")
        for name in ("lr",):
            if not getattr(self, name) > 0:
                out.append(f"gaifo.{name} must be > 0, got {getattr(self, name)}")
        for name in ("updates_per_iteration", "batch_size", "episode_steps"):
            if getattr(self, name) < 1:
                out.append(f"gaifo.{name} must be >= 1, got {getattr(self, name)}")
        return out


def expert_pairs(demo_features: list[np.ndarray], episode_steps: int) -> torch.Tensor:
    """(P, 2, D) pairs (frame t, frame t + stride) of every demo, stride = its length / episode_steps."""
    pairs = []
    for feats in demo_features:
        stride = max(1, round((len(feats) - 1) / episode_steps))
        if len(feats) <= stride:
            raise ValueError(f"a demo of {len(feats)} frames has no pair {stride} frames apart")
        pairs.append(np.stack([feats[:-stride], feats[stride:]], 1))
    return torch.as_tensor(np.concatenate(pairs), dtype=torch.float32)


class GAIfODiscriminator(nn.Module):
    def __init__(self, feature_dim: int, hidden_dims: list[int]):
        super().__init__()
        layers: list[nn.Module] = []
        width = 2 * feature_dim
        for h in hidden_dims:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """Logits (B,) that (before -> after) is an expert transition."""
        return self.net(torch.cat([before, after], -1)).squeeze(-1)


class GAIfOReward:
    """The discriminator, its optimiser and the expert pairs; `update` trains, `reward` scores."""

    def __init__(self, demo_features: list[np.ndarray], cfg: GAIfOConfig | None = None, seed: int = 0):
        self.cfg = cfg = cfg or GAIfOConfig()
        problems = cfg.problems()
        if problems:
            raise ValueError("; ".join(problems))
        if not demo_features:
            raise ValueError("GAIfO needs at least one successful demonstration")
        self.expert = expert_pairs(demo_features, cfg.episode_steps)
        # Standardise with the expert's statistics so the small MLP sees unit-scale inputs.
        flat = self.expert.reshape(-1, self.expert.shape[-1])
        self.mean, self.std = flat.mean(0), flat.std(0).clamp_min(1e-3)
        self.generator = torch.Generator().manual_seed(seed)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.discriminator = GAIfODiscriminator(self.expert.shape[-1], cfg.hidden_dims)
        self.optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=cfg.lr)

    def logits(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        return self.discriminator((before - self.mean) / self.std, (after - self.mean) / self.std)

    def update(self, agent_before: torch.Tensor, agent_after: torch.Tensor) -> dict[str, float]:
        """`updates_per_iteration` BCE steps on sampled expert vs these agent pairs."""
        stats = {"disc_loss": 0.0, "disc_expert_acc": 0.0, "disc_agent_acc": 0.0}
        n = self.cfg.batch_size
        for _ in range(self.cfg.updates_per_iteration):
            e = self.expert[torch.randint(len(self.expert), (n,), generator=self.generator)]
            a = torch.randint(len(agent_before), (n,), generator=self.generator)
            expert_logits = self.logits(e[:, 0], e[:, 1])
            agent_logits = self.logits(agent_before[a], agent_after[a])
            loss = F.binary_cross_entropy_with_logits(
                expert_logits, torch.ones_like(expert_logits)
            ) + F.binary_cross_entropy_with_logits(agent_logits, torch.zeros_like(agent_logits))
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            stats["disc_loss"] += loss.item() / self.cfg.updates_per_iteration
            stats["disc_expert_acc"] += (expert_logits > 0).float().mean().item() / self.cfg.updates_per_iteration
            stats["disc_agent_acc"] += (agent_logits < 0).float().mean().item() / self.cfg.updates_per_iteration
        return stats

    @torch.no_grad()
    def reward(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """-log(1 - D) = softplus(logit) per transition (B,): > 0, larger when expert-like."""
        return F.softplus(self.logits(before, after))
