"""Scripted demonstrators: >= 95% success on every task and cup, and their fail modes fail."""

import numpy as np
import pytest

from ucmr_policy.envs.demonstrator import ScriptedPourer, WavingPerformer
from ucmr_policy.envs.pouring_env import PouringEnv
from ucmr_policy.envs.specs import CUPS

EPISODES_PER_CUP = 20  # 10 robot + 10 human


def run_demo(env, seed, outcome):
    env.reset(seed=seed, options={"performer": ("robot", "human")[seed % 2]})
    demo = ScriptedPourer(env, np.random.default_rng(10_000 + seed), outcome)
    while not demo.done:
        _, _, term, trunc, info = env.step(demo.act())
        if term or trunc:
            break
    return info


@pytest.mark.parametrize("cup", sorted(CUPS))
@pytest.mark.parametrize("task", ["water", "quantitative", "sand"])
def test_scripted_demonstrator_succeeds(task, cup):
    env = PouringEnv(task=task, cup=cup, action_mode="continuous", observe_pixels=False)
    results = [run_demo(env, seed, "success") for seed in range(EPISODES_PER_CUP)]
    rate = np.mean([r["is_success"] for r in results])
    assert rate >= 0.95, [(r["in_target_ml"], r["spilled_ml"], r["collision"]) for r in results]
    if task == "quantitative":
        errors = [abs(r["in_target_ml"] - r["target_ml"]) for r in results]
        assert max(errors) <= 5.0


@pytest.mark.parametrize("target_fraction", [0.1, 1.0])
def test_quantitative_demonstrator_hits_every_paper_target(target_fraction):
    env = PouringEnv(
        task="quantitative", target_fraction=target_fraction, action_mode="continuous", observe_pixels=False
    )
    results = [run_demo(env, seed, "success") for seed in range(6)]
    assert all(r["is_success"] for r in results), [r["in_target_ml"] for r in results]


@pytest.mark.parametrize("outcome", ["spill", "overpour"])
@pytest.mark.parametrize("task", ["water", "quantitative", "sand"])
def test_failure_modes_fail_for_the_intended_reason(task, outcome):
    env = PouringEnv(task=task, action_mode="continuous", observe_pixels=False)
    for seed in range(4):
        info = run_demo(env, seed, outcome)
        assert not info["is_success"]
        assert not info["collision"]
        if outcome == "spill":
            assert info["spilled_ml"] > 5.0
        elif task == "quantitative":
            assert info["in_target_ml"] > info["target_ml"] + 5.0
        else:
            assert info["spilled_ml"] > 5.0  # ran over the rim


def test_waving_moves_an_empty_hand():
    env = PouringEnv(action_mode="continuous", observe_pixels=False)
    env.reset(seed=0, options={"mode": "wave", "performer": "human"})
    wave = WavingPerformer(env, np.random.default_rng(0))
    start = env.tool_pos.copy()
    for _ in range(40):
        _, _, term, _, info = env.step(wave.act())
        assert not term
    assert np.linalg.norm(env.tool_pos - start) > 0.03
    assert info["in_target_ml"] == 0.0 and info["audio_label"] == 0
