"""GaussianMLPPolicy, LinearFeatureBaseline and the synthetic bandit (paper Sec. III-C;
docs/design.md §7)."""

import numpy as np
import pytest
import torch

from dppt.policy import GaussianMLPPolicy, LinearBandit, LinearFeatureBaseline, linear_features


@pytest.mark.parametrize("state_dim, hidden", [(2, (32, 32)), (16, (32, 32)), (3, (8,))])
def test_initial_policy_is_standard_normal_for_every_input(state_dim, hidden):
    policy = GaussianMLPPolicy(state_dim, hidden=hidden, seed=0)
    states = np.random.default_rng(1).normal(scale=5.0, size=(200, state_dim))
    dist = policy.distribution(policy.as_tensor(states))
    assert torch.equal(dist.loc, torch.zeros(200, 5, dtype=torch.float64))
    assert torch.equal(dist.scale, torch.ones(200, 5, dtype=torch.float64))
    assert np.array_equal(policy.mean_action(states), np.zeros((200, 5)))
    samples = policy.sample(np.repeat(states[:1], 20000, axis=0), np.random.default_rng(2))
    assert np.all(np.abs(samples.mean(axis=0)) < 0.04)  # 4.5 standard errors
    assert np.all(np.abs(samples.std(axis=0) - 1) < 0.03)


def test_flat_parameters_round_trip_and_validate():
    policy = GaussianMLPPolicy(2, seed=0)
    assert policy.n_params == 2 * 32 + 32 + 32 * 32 + 32 + 32 * 5 + 5 + 5
    theta = np.random.default_rng(0).normal(size=policy.n_params)
    policy.set_flat(theta)
    assert np.array_equal(policy.get_flat(), theta)
    assert np.array_equal(policy.log_std.detach().numpy(), theta[:5])  # log_std comes first
    with pytest.raises(ValueError, match="flat must have"):
        policy.set_flat(theta[:-1])


def test_seed_fixes_the_initialisation():
    a, b, c = (GaussianMLPPolicy(4, seed=s) for s in (3, 3, 4))
    assert np.array_equal(a.get_flat(), b.get_flat())
    assert not np.array_equal(a.get_flat(), c.get_flat())


def test_mean_action_sample_shapes_and_bad_states():
    policy = GaussianMLPPolicy(2, seed=0)
    policy.set_flat(np.random.default_rng(0).normal(size=policy.n_params))
    s = np.array([[0.3, -0.2], [1.0, 2.0]])
    assert policy.mean_action(s).shape == (2, 5)
    assert np.allclose(policy.mean_action(s[0]), policy.mean_action(s)[0], rtol=1e-12)
    assert policy.sample(s[0], np.random.default_rng(0)).shape == (5,)
    with pytest.raises(ValueError, match=r"states must have shape \[n, 2\]"):
        policy.mean_action(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="state_dim"):
        GaussianMLPPolicy(0)


def test_min_std_bounds_sigma():
    policy = GaussianMLPPolicy(2, seed=0)
    with torch.no_grad():
        policy.log_std.fill_(-50.0)
    assert np.allclose(policy.std(), 1e-6)


def test_linear_feature_baseline_is_rllab_ridge():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(200, 3))
    coeffs = rng.normal(size=7)
    returns = linear_features(states) @ coeffs
    baseline = LinearFeatureBaseline()
    assert np.array_equal(baseline.predict(states), np.zeros(200))  # zero before the first fit
    baseline.fit(states, returns)
    assert np.allclose(baseline.coeffs, coeffs, atol=1e-6)
    phi = linear_features(np.array([[20.0, -30.0, 1.0]]))
    assert np.array_equal(phi, [[10.0, -10.0, 1.0, 100.0, 100.0, 1.0, 1.0]])  # clipped, squared, 1


def test_bandit_optimum_and_expected_reward():
    bandit = LinearBandit(2, seed=0)
    rng = np.random.default_rng(0)
    states = bandit.reset(4000, rng)
    assert np.array_equal(bandit.step(bandit.optimal_action(states)), np.zeros(4000))
    policy = GaussianMLPPolicy(2, seed=0)
    rewards = bandit.step(policy.sample(states, rng))
    expected = bandit.expected_reward(policy, states)
    assert abs(rewards.mean() - expected) < 4 * rewards.std() / np.sqrt(4000)
    with pytest.raises(ValueError, match="actions must have shape"):
        bandit.step(np.zeros((3, 5)))
