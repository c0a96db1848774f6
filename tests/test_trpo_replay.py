"""TRPO over every past attempt (dppt.algos.trpo_replay; docs/design.md §7): the importance
weights, the covariance adaptation and the errors (the bandit: tests/test_algorithms.py)."""

import numpy as np
import pytest

from dppt.algos import ReplayTRPO, make_algorithm
from dppt.policy import GaussianMLPPolicy, LinearBandit


def test_keeps_every_attempt_and_weights_the_first_batch_by_one():
    # σ fixed before the weights (std_rule="trust_region"): the first batch has π_old = β
    algo = ReplayTRPO(GaussianMLPPolicy(16, seed=0), std_rule="trust_region")
    bandit, rng = LinearBandit(16, seed=0), np.random.default_rng(0)
    for k in range(1, 4):
        states = bandit.reset(12, rng)
        actions = algo.act(states, rng)
        info = algo.update(states, actions, bandit.step(actions))
        assert info["buffer"] == 12 * k
        if k == 1:  # drawn from the current policy: every importance weight is 1
            assert info["effective_attempts"] == pytest.approx(12.0)
        else:  # older attempts count less once the policy has moved
            assert info["effective_attempts"] < 12 * k
    assert [len(b[0]) for b in algo.buffer] == [12, 12, 12]


def test_cma_sets_sigma_to_the_weighted_spread_of_the_good_actions_and_steps_the_mean():
    policy = GaussianMLPPolicy(2, seed=0)
    algo = ReplayTRPO(policy)
    states = np.random.default_rng(1).standard_normal((6, 2))
    actions = np.arange(30, dtype=float).reshape(6, 5) / 10
    adv = np.array([1.0, -1.0, 3.0, -2.0, 0.0, -1.0])
    algo.adapt_std(states, actions, adv)
    w = np.array([1.0, 0, 3.0, 0, 0, 0])
    expected = np.sqrt((w[:, None] * actions**2).sum(0) / w.sum())  # the mean is 0 at init
    np.testing.assert_allclose(policy.std(), expected, rtol=1e-9)
    # the natural-gradient step moves μ only under "cma", σ as well under "trust_region"
    bandit, rng = LinearBandit(2, seed=0), np.random.default_rng(0)
    for rule, moves_std in (("cma", False), ("trust_region", True)):
        algo = ReplayTRPO(GaussianMLPPolicy(2, seed=0), std_rule=rule)
        assert any(p is algo.policy.log_std for p in algo.trained_parameters()) is moves_std
        states = bandit.reset(25, rng)
        actions = algo.act(states, rng)
        assert algo.update(states, actions, bandit.step(actions))["accepted"]


def test_faithful_trpo_is_untouched_by_the_plus_defaults():
    trpo = make_algorithm("trpo", GaussianMLPPolicy(2))
    assert trpo.max_kl == 0.01 and len(trpo.trained_parameters()) == 7  # log σ + 3 layers
    replay = make_algorithm("trpo_replay", GaussianMLPPolicy(2))
    assert replay.max_kl == 0.1 and replay.std_rule == "cma" and replay.std_history == 3


def test_bad_arguments_raise_clear_value_errors():
    policy = GaussianMLPPolicy(2)
    with pytest.raises(ValueError, match="std_rule must be one of"):
        ReplayTRPO(policy, std_rule="adaptive")
    with pytest.raises(ValueError, match="value_ridge must be >= 0 and truncation > 0"):
        ReplayTRPO(policy, truncation=0.0)
    with pytest.raises(ValueError, match="std_history must be a positive integer"):
        ReplayTRPO(policy, std_history=0)
    with pytest.raises(ValueError, match="max_kl must be > 0"):
        ReplayTRPO(policy, max_kl=0.0)
