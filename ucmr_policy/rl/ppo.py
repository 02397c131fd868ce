"""Proximal Policy Optimization for a discrete actor and a value critic, written out in plain torch.

The update follows CleanRL's `ppo.py` line by line (GAE, clipped surrogate, clipped value loss,
entropy bonus, per-minibatch advantage normalisation, gradient-norm clipping), so it can be read top
to bottom. It is separate from the rollout: it sees only flat tensors of one iteration's transitions,
which is what lets Self-BC train the same actor with its own optimizer in between.

Protocol: `compute_gae` turns (T, N) rewards / values / done flags into advantages and returns;
`ppo_update(actor, critic, optimizer, batch, config, generator)` runs `update_epochs` passes of
`num_minibatches` shuffled minibatches and returns the mean of its diagnostics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical


@dataclass
class PPOConfig:
    """PPO hyperparameters: the paper fixes gamma and Adam's rate (§4.1.3); the rest are CleanRL's."""

    gamma: float = 0.99  # paper §4.1.3 "reward attenuation coefficient"
    lr: float = 1e-4  # paper §4.1.3: Adam, 0.0001
    adam_eps: float = 1e-5  # CleanRL
    anneal_lr: bool = True  # CleanRL: the rate falls linearly from lr to 0 over the run's updates
    gae_lambda: float = 0.95  # CleanRL (the paper is silent)
    clip_coef: float = 0.2  # CleanRL ppo.py
    clip_vloss: bool = True  # CleanRL
    ent_coef: float = 0.01  # CleanRL
    vf_coef: float = 0.5  # CleanRL
    max_grad_norm: float = 0.5  # CleanRL
    update_epochs: int = 4  # CleanRL
    num_minibatches: int = 4  # CleanRL
    norm_adv: bool = True  # CleanRL: per minibatch
    target_kl: float | None = None  # CleanRL: no early stop

    def problems(self) -> list[str]:
        out = []
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                out.append(f"ppo.{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("lr", "adam_eps", "clip_coef", "max_grad_norm"):
            if not getattr(self, name) > 0:
                out.append(f"ppo.{name} must be > 0, got {getattr(self, name)}")
        for name in ("ent_coef", "vf_coef"):
            if getattr(self, name) < 0:
                out.append(f"ppo.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("update_epochs", "num_minibatches"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                out.append(f"ppo.{name} must be an int >= 1, got {getattr(self, name)}")
        if self.target_kl is not None and self.target_kl <= 0:
            out.append(f"ppo.target_kl must be > 0 or null, got {self.target_kl}")
        return out


def annealed_lr(cfg: PPOConfig, iteration: int, total_iterations: int) -> float:
    """Adam's rate for update `iteration` (0-based) of `total_iterations` (CleanRL's linear anneal)."""
    if not cfg.anneal_lr:
        return cfg.lr
    return cfg.lr * max(0.0, 1.0 - iteration / total_iterations)


def layer_init(layer: nn.Linear, std: float = float(np.sqrt(2)), bias: float = 0.0) -> nn.Linear:
    """CleanRL's orthogonal init: gain sqrt(2) for hidden layers, 0.01 for the actor head, 1 for the critic head."""
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


def clocked(features: torch.Tensor, elapsed: torch.Tensor) -> torch.Tensor:
    """A time-aware critic's input: (B, D) features with the (B,) elapsed episode fraction appended."""
    return torch.cat([features, elapsed.reshape(-1, 1).to(features.dtype)], -1)


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a (T, N) rollout.

    `dones[t]` is 1 where the episode ended *at* step t (its reward is the last one), so the value of
    whatever follows is not bootstrapped. `last_values` (N,) is V of the state after step T-1 (ignored
    where that step ended an episode). Returns (advantages, returns), both (T, N).
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last_gae = torch.zeros_like(last_values)
    for t in reversed(range(steps)):
        next_values = last_values if t == steps - 1 else values[t + 1]
        not_done = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_values * not_done - values[t]
        last_gae = delta + gamma * gae_lambda * not_done * last_gae
        advantages[t] = last_gae
    return advantages, advantages + values


@dataclass
class PPOBatch:
    """One iteration's transitions, flat: features (B, D), actions (B,), and what PPO needs of them."""

    features: torch.Tensor
    actions: torch.Tensor
    logprobs: torch.Tensor
    values: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    critic_inputs: torch.Tensor | None = None  # what the critic reads, where it is not `features`

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def ppo_update(
    actor: nn.Module,
    critic: nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: PPOBatch,
    cfg: PPOConfig,
    generator: torch.Generator,
) -> dict[str, float]:
    """CleanRL's update: clipped surrogate + clipped value loss - entropy, grad-norm clipped."""
    n = len(batch)
    minibatch = max(n // cfg.num_minibatches, 1)
    params = [p for group in optimizer.param_groups for p in group["params"]]
    stats: dict[str, list[float]] = {k: [] for k in ("pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac")}
    for _ in range(cfg.update_epochs):
        order = torch.randperm(n, generator=generator)
        for start in range(0, n, minibatch):
            idx = order[start : start + minibatch]
            dist = Categorical(logits=actor(batch.features[idx]))
            new_logprob = dist.log_prob(batch.actions[idx])
            entropy = dist.entropy().mean()
            critic_in = batch.features if batch.critic_inputs is None else batch.critic_inputs
            new_value = critic(critic_in[idx]).squeeze(-1)
            log_ratio = new_logprob - batch.logprobs[idx]
            ratio = log_ratio.exp()
            with torch.no_grad():
                approx_kl = ((ratio - 1) - log_ratio).mean()
                clipfrac = ((ratio - 1.0).abs() > cfg.clip_coef).float().mean()

            adv = batch.advantages[idx]
            if cfg.norm_adv and len(idx) > 1:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()

            ret, old_value = batch.returns[idx], batch.values[idx]
            if cfg.clip_vloss:
                clipped = old_value + (new_value - old_value).clamp(-cfg.clip_coef, cfg.clip_coef)
                v_loss = 0.5 * torch.max((new_value - ret) ** 2, (clipped - ret) ** 2).mean()
            else:
                v_loss = 0.5 * ((new_value - ret) ** 2).mean()

            loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            optimizer.step()
            for key, value in (
                ("pg_loss", pg_loss),
                ("v_loss", v_loss),
                ("entropy", entropy),
                ("approx_kl", approx_kl),
                ("clipfrac", clipfrac),
            ):
                stats[key].append(float(value.detach()))
        if cfg.target_kl is not None and np.mean(stats["approx_kl"][-cfg.num_minibatches :]) > cfg.target_kl:
            break
    out = {k: float(np.mean(v)) for k, v in stats.items()}
    var_ret = float(batch.returns.var())
    out["explained_variance"] = (
        float("nan") if var_ret == 0 else 1.0 - float((batch.returns - batch.values).var()) / var_ret
    )
    return out
