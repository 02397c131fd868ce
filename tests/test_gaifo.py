"""GAIfO's discriminator and reward on toy transitions (no env, no encoder)."""

import numpy as np
import pytest
import torch

from ucmr_policy.rewards.gaifo import GAIfOConfig, GAIfOReward, expert_pairs


def toy_demos(rng, n_demos=4, length=41, dim=8):
    """Expert trajectories drift along +1 per frame in every feature."""
    return [(rng.normal(size=(1, dim)) + np.arange(length)[:, None] * 0.1).astype(np.float32) for _ in range(n_demos)]


def test_expert_pairs_are_one_robot_step_apart_in_demo_progress():
    feats = np.arange(41, dtype=np.float32)[:, None].repeat(3, 1)
    pairs = expert_pairs([feats], episode_steps=10)  # stride (41 - 1) / 10 = 4 frames
    assert pairs.shape == (37, 2, 3)
    assert torch.all(pairs[:, 1] - pairs[:, 0] == 4)


def test_discriminator_separates_expert_from_agent_transitions_and_rewards_the_expert():
    rng = np.random.default_rng(0)
    gaifo = GAIfOReward(toy_demos(rng), GAIfOConfig(updates_per_iteration=200, batch_size=64), seed=0)
    before = torch.as_tensor(rng.normal(size=(256, 8)), dtype=torch.float32) + 2.0
    agent_after = before - 0.4  # the agent moves the wrong way
    expert_after = before + 0.4
    stats = gaifo.update(before, agent_after)
    assert stats["disc_expert_acc"] > 0.8 and stats["disc_agent_acc"] > 0.8
    r_expert, r_agent = gaifo.reward(before, expert_after), gaifo.reward(before, agent_after)
    assert torch.all(r_agent >= 0)  # -log(1 - D) is positive
    assert r_expert.mean() > 5 * r_agent.mean()


def test_gaifo_update_is_reproducible_from_its_seed():
    rng = np.random.default_rng(1)
    demos = toy_demos(rng)
    before = torch.randn(64, 8, generator=torch.Generator().manual_seed(0))
    after = before - 0.4
    rewards = []
    for _ in range(2):
        g = GAIfOReward(demos, GAIfOConfig(updates_per_iteration=5), seed=3)
        g.update(before, after)
        rewards.append(g.reward(before, after))
    assert torch.equal(rewards[0], rewards[1])


def test_gaifo_rejects_bad_config_and_missing_demos_in_one_error():
    with pytest.raises(ValueError, match="lr.*batch_size"):
        GAIfOReward(toy_demos(np.random.default_rng(0)), GAIfOConfig(lr=0, batch_size=0))
    with pytest.raises(ValueError, match="at least one successful demonstration"):
        GAIfOReward([])
