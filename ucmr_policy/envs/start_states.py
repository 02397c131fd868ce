"""Per-env start states in a vector env (ACGD's demo resets).

Gymnasium's vector `reset(options=...)` gives every sub-env the same options, but a curriculum
starts each env somewhere else. Protocol: wrap each env in `StartStateWrapper`, then before a reset
call `set_start_states(envs, states, elapsed_steps)` with one `PourState` (or None: the normal start)
per env and, optionally, how many of the episode's steps each start counts as already taken (a start
halfway through a demo has half of the episode left). Each env's next reset consumes its state, so
an autoreset after that episode is a normal start again.
"""

from __future__ import annotations

import gymnasium as gym

from ucmr_policy.envs.pouring_env import PourState

PENDING_ATTR = "pending_start_state"
PENDING_STEPS_ATTR = "pending_elapsed_steps"


class StartStateWrapper(gym.Wrapper):
    """Passes a pending `PourState` to the next reset as `options["start_state"]`, once."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.pending_start_state: PourState | None = None
        self.pending_elapsed_steps = 0

    def reset(self, *, seed=None, options=None):
        if self.pending_start_state is not None:
            options = {**(options or {}), "start_state": self.pending_start_state}
            if self.pending_elapsed_steps:
                options["elapsed_steps"] = self.pending_elapsed_steps
            self.pending_start_state, self.pending_elapsed_steps = None, 0
        return self.env.reset(seed=seed, options=options)


def set_start_states(envs, states: list[PourState | None], elapsed_steps: list[int] | None = None) -> None:
    """One start state (or None) per sub-env of a vector env whose envs are `StartStateWrapper`s."""
    if len(states) != envs.num_envs:
        raise ValueError(f"need one start state per env ({envs.num_envs}), got {len(states)}")
    elapsed_steps = [0] * len(states) if elapsed_steps is None else [int(k) for k in elapsed_steps]
    if len(elapsed_steps) != len(states):
        raise ValueError(f"need one elapsed_steps per env ({envs.num_envs}), got {len(elapsed_steps)}")
    if any(k and s is None for k, s in zip(elapsed_steps, states, strict=True)):
        raise ValueError("elapsed_steps only go with a start state (a normal start is at step 0)")
    bad = [type(s).__name__ for s in states if s is not None and not isinstance(s, PourState)]
    if bad:
        raise ValueError(f"start states must be PourState or None, got {bad}")
    envs.set_attr(PENDING_ATTR, list(states))
    envs.set_attr(PENDING_STEPS_ATTR, elapsed_steps)
