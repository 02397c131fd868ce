"""PPO and Self-BC on toy problems: the algorithm pieces in `ucmr_policy.rl`, without the simulator."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from ucmr_policy.rl.ppo import PPOBatch, PPOConfig, annealed_lr, compute_gae, layer_init, ppo_update
from ucmr_policy.rl.self_bc import SelfBCConfig, SelfBCPool


def test_gae_matches_a_hand_computed_two_step_episode():
    """GAE with gamma=0.5, lambda=1 on one episode of two steps is the discounted return minus V."""
    rewards = torch.tensor([[1.0], [2.0]])
    values = torch.tensor([[0.5], [0.25]])
    dones = torch.tensor([[0.0], [1.0]])
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([100.0]), gamma=0.5, gae_lambda=1.0)
    # returns: step 1 = 2 (episode ends; the 100 after it is not bootstrapped), step 0 = 1 + 0.5 * 2
    assert torch.allclose(ret[:, 0], torch.tensor([2.0, 2.0]))
    assert torch.allclose(adv[:, 0], torch.tensor([1.5, 1.75]))


def test_gae_does_not_leak_across_an_episode_boundary():
    rewards = torch.tensor([[0.0], [10.0]])
    values = torch.zeros(2, 1)
    dones = torch.tensor([[1.0], [1.0]])  # two one-step episodes back to back
    adv, _ = compute_gae(rewards, values, dones, torch.zeros(1), gamma=0.99, gae_lambda=0.95)
    assert adv[0, 0] == 0.0 and adv[1, 0] == 10.0


class ChainTask:
    """10 steps; the state (one-hot, 5 states) says which of 6 actions pays 1. Optimal return = 10."""

    n_states, n_actions, horizon = 5, 6, 10

    def __init__(self, num_envs: int, seed: int):
        self.n = num_envs
        self.rng = np.random.default_rng(seed)
        self.good = np.array([3, 0, 5, 1, 4])  # the paying action of each state

    def rollout(self, actor, critic, generator):
        states = self.rng.integers(self.n_states, size=self.n)
        feats, acts, logps, vals, rews = [], [], [], [], []
        for _ in range(self.horizon):
            f = torch.eye(self.n_states)[states]
            with torch.no_grad():
                probs = torch.softmax(actor(f), -1)
                a = torch.multinomial(probs, 1, generator=generator).squeeze(-1)
                v = critic(f).squeeze(-1)
            r = torch.as_tensor(a.numpy() == self.good[states], dtype=torch.float32)
            feats.append(f), acts.append(a), logps.append(torch.log(probs[torch.arange(self.n), a])), vals.append(v)
            rews.append(r)
            states = self.rng.integers(self.n_states, size=self.n)
        dones = torch.zeros(self.horizon, self.n)
        dones[-1] = 1.0
        return [torch.stack(x) for x in (feats, acts, logps, vals, rews)] + [dones]


def _net(out_dim: int, head_std: float) -> nn.Module:
    return nn.Sequential(layer_init(nn.Linear(5, 32)), nn.Tanh(), layer_init(nn.Linear(32, out_dim), std=head_std))


def test_ppo_learns_a_toy_discrete_task_to_near_optimal_return(one_torch_thread):
    torch.manual_seed(0)
    actor, critic = _net(6, 0.01), _net(1, 1.0)
    cfg = PPOConfig(lr=3e-3)
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=cfg.lr, eps=cfg.adam_eps)
    task, gen = ChainTask(num_envs=16, seed=0), torch.Generator().manual_seed(0)
    returns = []
    for _ in range(60):
        feats, acts, logps, vals, rews, dones = task.rollout(actor, critic, gen)
        adv, ret = compute_gae(rews, vals, dones, torch.zeros(task.n), cfg.gamma, cfg.gae_lambda)
        batch = PPOBatch(
            feats.flatten(0, 1), acts.flatten(), logps.flatten(), vals.flatten(), adv.flatten(), ret.flatten()
        )
        ppo_update(actor, critic, opt, batch, cfg, gen)
        returns.append(float(rews.sum(0).mean()))
    assert np.mean(returns[:3]) < 3.0  # chance is 10/6
    assert np.mean(returns[-5:]) >= 9.0  # near the optimum of 10


def test_learning_rate_anneals_linearly_to_zero_unless_switched_off():
    cfg = PPOConfig(lr=1e-3)
    rates = [annealed_lr(cfg, i, 10) for i in range(12)]
    assert rates[0] == 1e-3 and rates[9] == pytest.approx(1e-4) and rates[10] == rates[11] == 0.0
    assert all(a > b for a, b in zip(rates[:10], rates[1:11]))
    assert annealed_lr(PPOConfig(lr=1e-3, anneal_lr=False), 9, 10) == 1e-3


def test_ppo_config_lists_every_problem():
    problems = PPOConfig(gamma=1.5, clip_coef=0.0, update_epochs=0).problems()
    assert len(problems) == 3 and any("gamma" in p for p in problems) and any("update_epochs" in p for p in problems)


def _pool(mode="step", **kw) -> SelfBCPool:
    return SelfBCPool(SelfBCConfig(mode=mode, start_episode=0, min_pool=1, **kw), feature_dim=2)


def test_self_bc_pool_admits_only_steps_above_the_running_mean_reward():
    pool = _pool()
    feats, acts = torch.randn(4, 2), torch.tensor([0, 1, 2, 3])
    assert pool.offer(feats, acts, np.array([0.0, 1.0, 2.0, 3.0]), np.zeros(4)) == 2  # alpha = 1.5: 2 and 3
    assert pool.alpha.mean == 1.5
    pool.clear()
    admitted = pool.offer(feats, acts, np.array([0.5, 1.5, 1.0, 2.0]), np.zeros(4))
    assert pool.alpha.mean == pytest.approx(1.375)  # the mean of all 8 rewards offered, these included
    assert admitted == 2  # 1.5 and 2.0 beat alpha; 1.0 does not
    f, a = pool.tensors()
    assert a.tolist() == [1, 3] and torch.equal(f, feats[[1, 3]])


def test_self_bc_trajectory_mode_admits_whole_episodes_above_the_mean_episode_reward():
    pool = _pool(mode="trajectory")
    pool.alpha.update([0.1])  # an earlier episode averaged 0.1; with these two, alpha = 0.5
    rewards = np.array([0.0, 2.0, 0.4, 0.4])  # episode 7 mean 1.0 (in), episode 8 mean 0.4 (out)
    admitted = pool.offer(torch.randn(4, 2), torch.tensor([0, 1, 2, 3]), rewards, np.array([7, 7, 8, 8]))
    assert admitted == 2 and pool.tensors()[1].tolist() == [0, 1]  # the 0.0 step comes with its episode


def test_self_bc_training_fits_the_pool_and_empties_it():
    pool = SelfBCPool(SelfBCConfig(start_episode=10, min_pool=64, epochs=30, lr=0.5), feature_dim=2)
    feats = torch.randn(64, 2)
    acts = (feats[:, 0] > 0).long()  # a linearly separable target
    pool.alpha.update(np.zeros(10_000))  # a long history of low rewards: all 64 beat alpha
    assert pool.offer(feats, acts, np.ones(64), np.zeros(64)) == 64
    assert not pool.ready(episodes_done=10)  # "after start_episode": 10 is not after 10
    assert pool.ready(episodes_done=11)
    actor = nn.Linear(2, 2)
    stats = pool.train(actor, torch.Generator().manual_seed(0))
    assert len(pool) == 0 and not pool.ready(episodes_done=100)
    assert stats["self_bc_pool"] == 64
    accuracy = float((actor(feats).argmax(-1) == acts).float().mean())
    assert accuracy > 0.9


def test_self_bc_pool_round_trips_through_its_checkpoint_state():
    pool = _pool()
    pool.offer(torch.randn(3, 2), torch.tensor([1, 2, 3]), np.array([1.0, 2.0, 3.0]), np.zeros(3))
    other = _pool()
    other.load_state(pool.state_tensors(), pool.state_scalars())
    assert torch.equal(other.tensors()[0], pool.tensors()[0]) and other.alpha.mean == pool.alpha.mean
