"""VPG (docs/design.md §7): one full-batch Adam step per iteration, lr 1e-3, Adam state kept."""

import numpy as np

from dppt.algos import VPG, train_policy
from dppt.policy import GaussianMLPPolicy, LinearBandit


def test_one_adam_step_per_update_with_state_kept():
    bandit, policy = LinearBandit(2, seed=0), GaussianMLPPolicy(2, seed=0)
    vpg, rng = VPG(policy), np.random.default_rng(0)
    for k in range(1, 4):
        states = bandit.reset(25, rng)
        actions = vpg.act(states, rng)
        before = policy.get_flat()
        info = vpg.update(states, actions, bandit.step(actions))
        step = np.abs(policy.get_flat() - before)
        assert step.max() <= 1e-3 * 1.2  # an Adam step is about lr per coordinate
        assert info["loss_after"] < info["loss_before"]
        assert all(s["step"] == k for s in vpg.optimizer.state.values())
    # the first step moves every coordinate with a gradient by exactly lr (Adam's first step)
    fresh = GaussianMLPPolicy(2, seed=0)
    vpg = VPG(fresh)
    states = bandit.reset(25, rng)
    actions = vpg.act(states, rng)
    before = fresh.get_flat()
    vpg.update(states, actions, bandit.step(actions))
    moved = np.abs(fresh.get_flat() - before)
    out = fresh.mean_net[-1]
    n_out = out.weight.numel() + out.bias.numel()
    assert np.allclose(moved[-n_out:], 1e-3, rtol=1e-4)  # the zero output layer has a gradient
    assert np.allclose(moved[5:-n_out], 0)  # hidden layers have none through a zero output layer


def test_vpg_gradient_points_uphill():
    """With a larger step the same estimator learns the bandit: the gradient is right."""
    eval_states = np.random.default_rng(99).normal(size=(2000, 2))
    for seed in range(3):
        bandit = LinearBandit(2, seed=100 + seed)
        policy = GaussianMLPPolicy(2, seed=seed)
        initial = bandit.expected_reward(policy, eval_states)
        _, policy = train_policy(bandit, VPG(policy, learning_rate=0.03), seed=seed)
        assert bandit.expected_reward(policy, eval_states) > initial + 2.0
