"""Env snapshots restore bit-identically; a reset at a demo's state starts from its pose and volumes."""

import numpy as np
import pytest

from ucmr_policy.envs.demonstrator import ScriptedPourer
from ucmr_policy.envs.pouring_env import PouringEnv, PourState

ACTIONS = [4, 4, 4, 2, 5, 1, 3, 5]  # tilts into the pour, moves while flowing, untilts


def play(env, actions):
    out = []
    for a in actions:
        obs, reward, term, trunc, info = env.step(a)
        out.append((obs, reward, term, trunc, info))
    return out


def same(a, b):
    """Observations and infos equal to the bit (arrays compared exactly)."""
    for (oa, ra, ta, tra, ia), (ob, rb, tb, trb, ib) in zip(a, b, strict=True):
        assert (ra, ta, tra) == (rb, tb, trb)
        for k in oa:
            assert np.array_equal(oa[k], ob[k]), k
        assert ia.keys() == ib.keys()
        for k in ia:
            assert np.array_equal(np.asarray(ia[k]), np.asarray(ib[k])), k


def test_restore_then_step_gives_exactly_what_the_original_run_gave():
    env = PouringEnv(image_size=32)
    env.reset(seed=3)
    play(env, ACTIONS[:2])
    snap = env.snapshot()
    original = play(env, ACTIONS[2:])
    assert original[-1][4]["in_target_ml"] > 0  # the part after the snapshot pours: there is state to get right
    next_start, _ = env.reset()  # unseeded: drawn from the env's generator, part of the state
    first_obs = env.restore(snap)
    assert np.array_equal(first_obs["pixels"], snap.fields["_last_frame"])
    same(play(env, ACTIONS[2:]), original)
    assert np.array_equal(env.reset()[0]["pixels"], next_start["pixels"])
    env.restore(snap)  # a snapshot survives being restored
    same(play(env, ACTIONS[2:]), original)


def test_a_snapshot_restores_into_another_env_built_the_same_way():
    a, b = PouringEnv(image_size=32), PouringEnv(image_size=32)
    a.reset(seed=5)
    play(a, ACTIONS[:3])
    snap = a.snapshot()
    b.reset(seed=99, options={"performer": "human"})  # whatever b was doing is overwritten
    b.restore(snap)
    same(play(b, ACTIONS[3:]), play(a, ACTIONS[3:]))


def test_restore_rejects_a_foreign_snapshot():
    env = PouringEnv(image_size=32)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="EnvSnapshot"):
        env.restore({"qpos": []})
    other = PouringEnv(image_size=48)
    other.reset(seed=0)
    with pytest.raises(ValueError, match="image size"):
        env.restore(other.snapshot())
    wide = PouringEnv(image_size=32, cup="green_wide")
    wide.reset(seed=0)
    with pytest.raises(ValueError, match="another cup"):
        env.restore(wide.snapshot())


def test_a_robot_reset_at_a_human_demo_moment_has_that_moments_volumes_and_pose():
    demo_env = PouringEnv(image_size=32, action_mode="continuous", performer="human")
    demo_env.reset(seed=11)
    demo = ScriptedPourer(demo_env, np.random.default_rng(11), outcome="success")
    for _ in range(80):  # well into the pour
        demo_env.step(demo.act())
    state = demo_env.pour_state()
    assert state.in_target_ml > 5 and state.remaining_ml > 5
    robot = PouringEnv(image_size=32, performer="robot")
    _, info = robot.reset(seed=0, options={"start_state": state})
    assert info["in_target_ml"] == state.in_target_ml
    assert info["spilled_ml"] == state.spilled_ml
    assert info["remaining_ml"] == state.remaining_ml
    assert np.allclose(robot.tool_pos, state.tool_pos) and robot.tool_tilt == pytest.approx(state.tool_tilt_rad)
    assert robot.pour_state() == state
    # Nothing was kept from the human: a normal reset afterwards is the normal start again.
    _, info = robot.reset(seed=0)
    assert info["in_target_ml"] == 0.0 and info["remaining_ml"] == info["initial_ml"]


def test_start_states_that_do_not_add_up_or_are_not_pour_states_are_rejected():
    env = PouringEnv(image_size=32)
    bad = PourState((0.4, 0.0, 0.2), 1.0, remaining_ml=10.0, in_target_ml=10.0, spilled_ml=0.0)
    with pytest.raises(ValueError, match="add up to the initial"):
        env.reset(seed=0, options={"start_state": bad})
    with pytest.raises(ValueError, match="PourState"):
        env.reset(seed=0, options={"start_state": {"tool_pos": (0, 0, 0)}})
    with pytest.raises(ValueError, match="needs a pour episode"):
        env.reset(seed=0, options={"start_state": bad, "mode": "wave"})
