"""Whole-episode rollouts from a gymnasium vector env with same-step autoreset.

Protocol. Every env starts an episode from an explicit seed (`envs.reset(seed=seeds)`), and the
rollout runs until each has ended once. Gymnasium 1.x vector envs autoreset by default on the *next*
step, which would slip one junk transition (reset observation, ignored action) into every 10-step
episode; these envs must use `AutoresetMode.SAME_STEP`: the step that ends an episode returns the
*reset* observation and puts the episode's true last observation in `info["final_obs"]` and its info
in `info["final_info"]`. The rollout takes the robot's view after each step from there, and an env
that has finished is masked (`valid`) until every env has. Nothing is carried over between calls, so
a training run can be checkpointed between rollouts without any env state.

What is read from the env: the camera image, the joints (`agent_pos`, for an actor that takes them)
and the step's audio (`info["audio_chunk"]`) - what a robot perceives. The env's own reward and its
truth keys (volumes, labels, success) are not read.

The next action needs only the encoder's features, so each step's reward (formants of its audio and
the similarities) is computed on a worker thread while the envs simulate the next step; rewards are
gathered when the rollout ends. `reward_fn` must therefore be a function of its arguments and of its
own earlier calls in this rollout only (it is called once per step, in step order, on one worker:
the listening reward's listeners keep their state across an episode's steps that way), never of
state the main thread changes.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch

from ucmr_policy.constants import OBS_AGENT_POS, OBS_PIXELS

AUDIO_CHUNK_KEY = "audio_chunk"


@dataclass
class EpisodeBatch:
    """(T, N) tensors of one rollout; `valid` masks the steps after an env's episode ended."""

    features: torch.Tensor  # (T, N, D) what the policy observed (`observe`) when it chose the action
    next_features: torch.Tensor  # (T, N, D') reward-space features of what the robot saw after the action
    actions: torch.Tensor  # (T, N) long
    logprobs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor  # 1.0 at the last step of each episode
    elapsed: torch.Tensor  # (T, N) step / max_steps when the action was chosen: the critic's clock
    valid: torch.Tensor  # bool
    parts: dict[str, torch.Tensor]  # reward components per step, for logging

    @property
    def num_episodes(self) -> int:
        return int(self.valid.shape[1])

    def flat(self, name: str) -> torch.Tensor:
        return getattr(self, name)[self.valid]

    def episode_ids(self, first_id: int = 0) -> np.ndarray:
        """Episode id of every valid step (flattened in the same order as `flat`)."""
        ids = torch.arange(self.num_episodes).expand_as(self.valid) + first_id
        return ids[self.valid].numpy()

    def episode_returns(self) -> torch.Tensor:
        return (self.rewards * self.valid).sum(0)


def images_of(observations: dict) -> torch.Tensor:
    """(N, H, W, 3) uint8 camera frames of a vector observation -> (N, 3, H, W) uint8 tensor."""
    return torch.as_tensor(np.asarray(observations[OBS_PIXELS])).permute(0, 3, 1, 2).contiguous()


def states_of(observations: dict) -> torch.Tensor:
    """(N, S) joint positions of a vector observation."""
    return torch.as_tensor(np.asarray(observations[OBS_AGENT_POS], dtype=np.float32))


def final_view(next_obs: dict, info: dict, done: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    """The robot's image, joints and audio at the end of this step, for every env (final ones where it ended)."""
    images = np.array(next_obs[OBS_PIXELS], copy=True)
    states = np.array(next_obs[OBS_AGENT_POS], dtype=np.float32, copy=True)
    audio = np.array(info[AUDIO_CHUNK_KEY], dtype=np.float32, copy=True)
    if done.any():
        final_obs, final_info = info.get("final_obs"), info.get("final_info")
        if final_obs is None or final_info is None:
            raise RuntimeError(
                "an episode ended but the vector env gave no final_obs/final_info: "
                "make it with autoreset_mode=AutoresetMode.SAME_STEP"
            )
        for i in np.flatnonzero(done):
            images[i] = final_obs[i][OBS_PIXELS]
            states[i] = final_obs[i][OBS_AGENT_POS]
            audio[i] = final_info[AUDIO_CHUNK_KEY][i]
    return torch.as_tensor(images).permute(0, 3, 1, 2).contiguous(), torch.as_tensor(states), audio


def collect_episodes(
    envs,
    policy,
    reward_fn: Callable[[torch.Tensor, np.ndarray, np.ndarray], tuple[torch.Tensor, dict[str, torch.Tensor]]],
    seeds: list[int],
    max_steps: int,
    generator: torch.Generator,
    start_steps: np.ndarray | None = None,
    reward_features: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> EpisodeBatch:
    """Run one episode per env, sampling actions from `policy`; reward each step with `reward_fn`.

    `policy` needs `observe(images, state, elapsed)` (what its heads take), `encoder_part(x)`,
    `distribution(x)` and `value(x, elapsed)`; `reward_fn(features_after, audio_after, step_number)`
    returns (rewards, parts), where the features are `reward_features(images)` (default: the frozen
    encoder's features inside what the policy observes; a policy that trains its encoder end to end
    is rewarded through a frozen one). `start_steps`
    (per env, default 0) are the steps an episode starts at: an ACGD start mid-demo begins at step k
    of the episode (the env was reset with `elapsed_steps=k`), so its clock and step numbers do too.
    """
    n = envs.num_envs
    if len(seeds) != n:
        raise ValueError(f"need one seed per env ({n}), got {len(seeds)}")
    start = np.zeros(n, int) if start_steps is None else np.asarray(start_steps, int)
    if start.shape != (n,) or start.min() < 0 or start.max() >= max_steps:
        raise ValueError(f"start_steps must be one step in [0, {max_steps}) per env, got {start.tolist()}")
    obs, _ = envs.reset(seed=list(seeds))
    features = policy.observe(images_of(obs), states_of(obs), torch.as_tensor(start / max_steps, dtype=torch.float32))
    rows: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("features", "next_features", "actions", "logprobs", "values")
    }
    dones, valid, elapsed, pending = [], [], [], []
    alive = np.ones(n, bool)
    with torch.no_grad(), ThreadPoolExecutor(max_workers=1) as rewarder:
        for t in range(max_steps):
            dist = policy.distribution(features)
            actions = torch.multinomial(dist.probs, 1, generator=generator).squeeze(-1)
            clock = torch.as_tensor((start + t) / max_steps, dtype=torch.float32)
            values = policy.value(features, clock)
            next_obs, _, terminated, truncated, info = envs.step(env_actions(envs, actions))
            done = np.asarray(terminated) | np.asarray(truncated)
            images_after, states_after, audio_after = final_view(next_obs, info, done)
            # An env that already ended (masked) would count past the episode's last step: hold it there.
            steps = np.minimum(start + t + 1, max_steps)
            clock_after = torch.as_tensor(steps / max_steps, dtype=torch.float32)
            features_after = policy.observe(images_after, states_after, clock_after)
            if reward_features is None:
                rewarded = policy.encoder_part(features_after)
            else:
                rewarded = reward_features(images_after)
            pending.append(rewarder.submit(reward_fn, rewarded, audio_after, steps))
            rows["features"].append(features)
            rows["next_features"].append(rewarded)
            rows["actions"].append(actions)
            rows["logprobs"].append(dist.log_prob(actions))
            rows["values"].append(values)
            valid.append(torch.as_tensor(alive.copy()))
            elapsed.append(clock)
            dones.append(torch.as_tensor(done & alive, dtype=torch.float32))
            alive &= ~done
            # Envs that ended were reset by the vector env; their rows are masked until all have ended.
            features = features_after
            if not alive.any():
                break
        rewards, parts = [], {}
        for future in pending:
            step_rewards, step_parts = future.result()
            rewards.append(step_rewards.float())
            for k, v in step_parts.items():
                parts.setdefault(k, []).append(v.float())
    if alive.any():
        raise RuntimeError(f"{int(alive.sum())} episodes did not end within {max_steps} steps")
    stack = {k: torch.stack(v) for k, v in rows.items()}
    return EpisodeBatch(
        **stack,
        rewards=torch.stack(rewards),
        dones=torch.stack(dones),
        elapsed=torch.stack(elapsed),
        valid=torch.stack(valid),
        parts={k: torch.stack(v) for k, v in parts.items()},
    )


def env_actions(envs, actions: torch.Tensor) -> np.ndarray:
    """Action indices in the form the env's action space takes (indices, or one-hot for a Box)."""
    space = envs.single_action_space
    idx = actions.numpy()
    if getattr(space, "shape", ()) and len(space.shape) == 1 and space.shape[0] > 1:
        onehot = np.zeros((len(idx), space.shape[0]), np.float32)
        onehot[np.arange(len(idx)), idx] = 1.0
        return onehot
    return idx
