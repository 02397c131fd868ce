"""Seeded evaluation episodes: success rate and volumes, read from the simulator's truth.

This is the one place in `rl/` that reads `is_success`, `in_target_ml` and `spilled_ml`: evaluation,
never training (the training warm-up plays its episodes through `evaluate_without_truth`).
Episodes run in batches of `envs.num_envs` with seeds `seeds[i]`, through the same
same-step-autoreset vector envs as training (the ending step's info is in `info["final_info"]`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ucmr_policy.rl.rollout import env_actions, images_of, states_of

Actor = Callable[[dict, int], np.ndarray]  # (vector observation, steps since reset) -> env actions


def evaluate(envs, act: Actor, seeds: list[int], max_steps: int, truth: bool = True) -> list[dict]:
    """Per-episode {seed, success, in_target_ml, spilled_ml, steps}; `act(obs, t)` returns env actions
    for step t (0 at reset) of every env's episode (they start together).

    `truth=False` plays the episodes without reading any truth key (per episode: seed and steps only).
    """
    n = envs.num_envs
    out: list[dict] = []
    for start in range(0, len(seeds), n):
        batch = list(seeds[start : start + n])
        pad = batch + [batch[-1]] * (n - len(batch))  # a short last batch: extra envs are ignored
        obs, _ = envs.reset(seed=pad)
        alive = np.ones(n, bool)
        results: list[dict | None] = [None] * n
        for t in range(max_steps):
            obs, _, terminated, truncated, info = envs.step(act(obs, t))
            done = (np.asarray(terminated) | np.asarray(truncated)) & alive
            for i in np.flatnonzero(done):
                if not truth:
                    results[i] = {"seed": int(pad[i]), "steps": t + 1}
                    continue
                fin = info["final_info"]
                results[i] = {
                    "seed": int(pad[i]),
                    "success": bool(fin["is_success"][i]),
                    "in_target_ml": float(fin["in_target_ml"][i]),
                    "spilled_ml": float(fin["spilled_ml"][i]),
                    "steps": t + 1,
                }
            alive &= ~done
            if not alive.any():
                break
        if alive.any():
            raise RuntimeError(f"{int(alive.sum())} evaluation episodes did not end within {max_steps} steps")
        out.extend(results[: len(batch)])
    return out


def evaluate_without_truth(envs, act: Actor, seeds: list[int], max_steps: int) -> list[dict]:
    """`evaluate` for training-time use (warm-up): plays the episodes, reads nothing of the truth."""
    return evaluate(envs, act, seeds, max_steps, truth=False)


def summarise(episodes: list[dict]) -> dict:
    success = np.array([e["success"] for e in episodes], float)
    return {
        "episodes": len(episodes),
        "success_rate": float(success.mean()) if len(success) else float("nan"),
        "in_target_ml": float(np.mean([e["in_target_ml"] for e in episodes])),
        "spilled_ml": float(np.mean([e["spilled_ml"] for e in episodes])),
    }


def greedy_actions(policy, envs, max_steps: int) -> Actor:
    """The policy's most likely action on each env's camera frame (and, for an actor that takes them,
    its joints and the clock t / max_steps), in the env's action format."""

    def act(obs: dict, t: int) -> np.ndarray:
        with torch.no_grad():
            index = policy.actor(policy.observe(images_of(obs), states_of(obs), torch.tensor(t / max_steps))).argmax(-1)
        return env_actions(envs, index)

    return act


def random_actions(envs, seed: int) -> Actor:
    """Uniformly random macro actions (the floor row of the evaluation table)."""
    rng = np.random.default_rng(seed)
    n_actions = int(getattr(envs.single_action_space, "n", 0) or envs.single_action_space.shape[0])

    def act(obs: dict, t: int) -> np.ndarray:
        return env_actions(envs, torch.as_tensor(rng.integers(n_actions, size=envs.num_envs)))

    return act
