"""Self-behavioural cloning (paper §3.3.1, Alg. 1): the actor imitates its own above-average steps.

Protocol. During RL every transition is offered to `SelfBCPool.offer(features, actions, rewards,
episode_ids)`. The threshold alpha is the running mean of every reward offered so far ("alpha is the
average of the current reward values", §3.1); it is updated *before* the batch is judged, so a batch
is compared with the mean of everything seen so far, itself included (so the first batch is judged
against its own mean, not admitted whole). In `"step"` mode (Alg. 1, lines 11-12) a step whose reward
exceeds alpha enters the pool; in `"trajectory"` mode (the text of §3.3.1) every step of an episode
whose mean reward exceeds the running mean of episode means enters. Once `ready(episode)` (after
`start_episode` episodes and with at least `min_pool` pairs), `train(actor, generator)` runs
`epochs` passes of cross-entropy on the pool with SGD and empties it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

SELF_BC_MODES = ("step", "trajectory")


@dataclass
class SelfBCConfig:
    """Self-BC schedule and optimiser; defaults are the paper's (§4.1.3)."""

    enabled: bool = True
    mode: str = "step"  # Alg. 1 judges each step; "trajectory" judges whole episodes
    start_episode: int = 5000  # §4.1.3: Self-BC starts after 5,000 RL episodes
    min_pool: int = 1000  # §4.1.3: ... once the pool holds more than 1,000 pairs
    epochs: int = 5  # §4.1.3
    batch_size: int = 32  # §4.1.3
    lr: float = 4e-4  # §4.1.3: SGD, 0.0004

    def problems(self) -> list[str]:
        out = []
        if self.mode not in SELF_BC_MODES:
            out.append(f"self_bc.mode must be one of {SELF_BC_MODES}, got {self.mode!r}")
        for name in ("start_episode",):
            if getattr(self, name) < 0:
                out.append(f"self_bc.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("min_pool", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                out.append(f"self_bc.{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            out.append(f"self_bc.lr must be > 0, got {self.lr}")
        return out


class RunningMean:
    """Mean of every value seen so far (exact, order independent up to float rounding)."""

    def __init__(self) -> None:
        self.total, self.count = 0.0, 0

    def update(self, values: np.ndarray) -> None:
        values = np.asarray(values, np.float64).ravel()
        self.total += float(values.sum())
        self.count += int(values.size)

    @property
    def mean(self) -> float:
        return self.total / self.count if self.count else float("-inf")


class SelfBCPool:
    """(feature, action) pairs of above-alpha steps, the alpha statistics, and the cloning step."""

    def __init__(self, cfg: SelfBCConfig, feature_dim: int):
        self.cfg = cfg
        self.feature_dim = feature_dim
        self.alpha = RunningMean()  # over step rewards ("step" mode) or episode means ("trajectory")
        self._features: list[torch.Tensor] = []
        self._actions: list[torch.Tensor] = []
        self.trainings = 0

    def __len__(self) -> int:
        return int(sum(len(a) for a in self._actions))

    def offer(self, features: torch.Tensor, actions: torch.Tensor, rewards: np.ndarray, episode_ids: np.ndarray) -> int:
        """Admit the transitions that beat alpha; returns how many were admitted."""
        rewards = np.asarray(rewards, np.float64)
        if self.cfg.mode == "step":
            self.alpha.update(rewards)
            keep = rewards > self.alpha.mean
        else:
            episode_ids = np.asarray(episode_ids)
            uniq, inverse = np.unique(episode_ids, return_inverse=True)
            means = np.bincount(inverse, weights=rewards) / np.bincount(inverse)
            self.alpha.update(means)
            keep = (means > self.alpha.mean)[inverse]
        idx = torch.as_tensor(np.flatnonzero(keep), dtype=torch.long)
        if len(idx):
            self._features.append(features[idx].detach().float().cpu())
            self._actions.append(actions[idx].detach().long().cpu())
        return int(len(idx))

    def ready(self, episodes_done: int) -> bool:
        return self.cfg.enabled and episodes_done > self.cfg.start_episode and len(self) >= self.cfg.min_pool

    def train(self, actor: nn.Module, generator: torch.Generator) -> dict[str, float]:
        """Cross-entropy on the pool for `epochs` passes (a fresh SGD each time, as a separate offline phase)."""
        features, actions = self.tensors()
        optimizer = torch.optim.SGD(actor.parameters(), lr=self.cfg.lr)
        losses = []
        for _ in range(self.cfg.epochs):
            order = torch.randperm(len(actions), generator=generator)
            for start in range(0, len(order), self.cfg.batch_size):
                idx = order[start : start + self.cfg.batch_size]
                loss = F.cross_entropy(actor(features[idx]), actions[idx])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                losses.append(float(loss.detach()))
        size = len(actions)
        self.clear()
        self.trainings += 1
        return {"self_bc_loss": float(np.mean(losses)), "self_bc_pool": float(size)}

    def clear(self) -> None:
        self._features, self._actions = [], []

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor]:
        if not self._actions:
            return torch.zeros(0, self.feature_dim), torch.zeros(0, dtype=torch.long)
        return torch.cat(self._features), torch.cat(self._actions)

    # -- checkpointing: tensors for safetensors, scalars for JSON --------------------------------
    def state_tensors(self) -> dict[str, torch.Tensor]:
        features, actions = self.tensors()
        return {"self_bc.features": features.contiguous(), "self_bc.actions": actions.contiguous()}

    def state_scalars(self) -> dict:
        return {"alpha_total": self.alpha.total, "alpha_count": self.alpha.count, "trainings": self.trainings}

    def load_state(self, tensors: dict[str, torch.Tensor], scalars: dict) -> None:
        self.clear()
        if len(tensors["self_bc.actions"]):
            self._features = [tensors["self_bc.features"].float()]
            self._actions = [tensors["self_bc.actions"].long()]
        self.alpha.total, self.alpha.count = float(scalars["alpha_total"]), int(scalars["alpha_count"])
        self.trainings = int(scalars["trainings"])
