"""Per-env start states reach the right sub-env of a vector env, once."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from ucmr_policy.envs.pouring_env import PouringEnv, PourState
from ucmr_policy.envs.start_states import StartStateWrapper, set_start_states


def make_envs(n=2):
    fns = [lambda: StartStateWrapper(PouringEnv(image_size=16, max_episode_steps=1)) for _ in range(n)]
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)


def test_each_env_starts_from_its_own_state_once():
    envs = make_envs()
    probe = PouringEnv(image_size=16)
    probe.reset(seed=0)
    start = probe.pour_state()
    state = PourState(start.tool_pos, start.tool_tilt_rad, remaining_ml=start.remaining_ml - 30.0,
                      in_target_ml=25.0, spilled_ml=5.0)  # fmt: skip
    set_start_states(envs, [state, None])
    _, info = envs.reset(seed=[1, 2])
    assert info["in_target_ml"].tolist() == [25.0, 0.0] and info["spilled_ml"].tolist() == [5.0, 0.0]
    _, _, _, trunc, info = envs.step(np.array([0, 0]))  # one-step episodes: both autoreset here
    assert trunc.all()
    assert info["final_info"]["in_target_ml"][0] >= 25.0  # the episode that ended began mid-pour
    assert info["in_target_ml"].tolist() == [0.0, 0.0]  # the autoreset is a normal start
    envs.close()


def test_start_states_must_be_one_per_env_and_pour_states():
    envs = make_envs()
    with pytest.raises(ValueError, match="one start state per env"):
        set_start_states(envs, [None])
    with pytest.raises(ValueError, match="PourState or None"):
        set_start_states(envs, [None, {"tool_pos": (0, 0, 0)}])
    envs.close()


def test_a_start_with_elapsed_steps_has_only_the_rest_of_the_episode_left():
    envs = gym.vector.SyncVectorEnv(
        [lambda: StartStateWrapper(PouringEnv(image_size=16, max_episode_steps=4)) for _ in range(2)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    probe = PouringEnv(image_size=16)
    probe.reset(seed=0)
    set_start_states(envs, [probe.pour_state(), None], elapsed_steps=[3, 0])
    envs.reset(seed=[1, 2])
    _, _, _, trunc, _ = envs.step(np.array([0, 0]))
    assert trunc.tolist() == [True, False]  # 3 of 4 steps counted as taken: one step left
    for _ in range(3):
        _, _, _, trunc, _ = envs.step(np.array([0, 0]))
    assert trunc.tolist() == [False, True]  # the autoreset started env 0 at step 0 again
    with pytest.raises(ValueError, match="only go with a start state"):
        set_start_states(envs, [None, None], elapsed_steps=[1, 0])
    with pytest.raises(ValueError, match="elapsed_steps must be an int in"):
        PouringEnv(image_size=16, max_episode_steps=4).reset(seed=0, options={"elapsed_steps": 4})
    envs.close()
