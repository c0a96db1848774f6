"""REPS (docs/design.md §7): dual gradient, KL bound of the contextual weights, the faithful
dual's flaw."""

import numpy as np
import pytest

from dppt.algos import CORRECTED, REPS, train_policy
from dppt.algos.reps import reps_dual, reps_weights
from dppt.policy import GaussianMLPPolicy, LinearBandit, linear_features

SEEDS = range(5)
KL_TOL = 1e-3  # L-BFGS-B stops at |∂g/∂η| = |ε - KL| ≤ 1e-5 when it converges; we allow 1e-3


def first_update(dual, state_dim=2, seed=0):
    bandit, rng = LinearBandit(state_dim, seed=100 + seed), np.random.default_rng(seed)
    reps = REPS(GaussianMLPPolicy(state_dim, seed=seed), dual=dual, seed=seed)
    states = bandit.reset(25, rng)
    actions = reps.act(states, rng)
    rewards = bandit.step(actions)
    return reps, states, rewards, reps.update(states, actions, rewards), rng


@pytest.mark.parametrize("contextual, ridge", [(False, 0.0), (True, 0.0), (True, 1.0)])
def test_dual_gradient_matches_finite_differences(contextual, ridge):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(25, 2))
    features, rewards = linear_features(states), -rng.exponential(5.0, size=25)
    for _ in range(5):
        x = np.concatenate([[rng.uniform(0.5, 20)], rng.normal(size=features.shape[1])])
        _, grad = reps_dual(x, rewards, features, 0.5, contextual, ridge)
        h = 1e-6
        fd = np.array(
            [
                (
                    reps_dual(x + h * e, rewards, features, 0.5, contextual, ridge)[0]
                    - reps_dual(x - h * e, rewards, features, 0.5, contextual, ridge)[0]
                )
                / (2 * h)
                for e in np.eye(len(x))
            ]
        )
        assert np.allclose(grad, fd, rtol=1e-5, atol=1e-7)


def test_rllab_dual_is_unbounded_below_and_contextual_is_not():
    rng = np.random.default_rng(0)
    features = linear_features(rng.normal(size=(25, 2)))
    rewards = -rng.exponential(5.0, size=25)
    x = np.concatenate([[3.0], rng.normal(size=features.shape[1])])
    const = np.zeros_like(x)
    const[-1] = 1.0  # the constant feature's coefficient
    g = {c: reps_dual(x, rewards, features, 0.5, c)[0] for c in (False, True)}
    for t in (1.0, 1e3, 1e6):
        assert reps_dual(x + t * const, rewards, features, 0.5, False)[0] == pytest.approx(
            g[False] - t, rel=1e-9, abs=1e-6
        )
        assert reps_dual(x + t * const, rewards, features, 0.5, True)[0] == pytest.approx(
            g[True], rel=1e-9, abs=1e-6
        )


@pytest.mark.parametrize("seed", SEEDS)
def test_faithful_dual_diverges_and_its_weights_ignore_the_rewards(seed):
    reps, states, rewards, info, rng = first_update("rllab", seed=seed)
    assert info["dual_after"] < -1e6  # walked down the unbounded direction
    phi = linear_features(states)
    w = reps_weights(reps.eta, reps.v, rewards, phi)
    w_shuffled = reps_weights(reps.eta, reps.v, rng.permutation(rewards), phi)
    assert np.allclose(w / w.sum(), w_shuffled / w_shuffled.sum(), rtol=0, atol=1e-9)

    ctx, states, rewards, _, rng = first_update("contextual", seed=seed)
    phi = linear_features(states)
    w = reps_weights(ctx.eta, ctx.v, rewards, phi)
    w_shuffled = reps_weights(ctx.eta, ctx.v, rng.permutation(rewards), phi)
    assert np.abs(w / w.sum() - w_shuffled / w_shuffled.sum()).max() > 0.05


@pytest.mark.parametrize("state_dim", [2, 16])
def test_corrected_reps_respects_the_kl_bound_and_improves_the_bandit_in_every_seed(state_dim):
    """25 episodes x 15 iterations (the train_policy defaults); see reps.py for the numbers."""
    eval_states = np.random.default_rng(99).normal(size=(2000, state_dim))
    for seed in SEEDS:
        bandit = LinearBandit(state_dim, seed=100 + seed)
        initial = bandit.expected_reward(GaussianMLPPolicy(state_dim, seed=seed), eval_states)
        reps = REPS(GaussianMLPPolicy(state_dim, seed=seed), **CORRECTED["reps"], seed=seed)
        record, policy = train_policy(bandit, reps, seed=seed)
        assert len(record) == 15
        assert (record.weights_kl <= 0.5 + KL_TOL).all()
        assert (record.weights_kl >= 0.5 - KL_TOL).all()  # the bound is active at the optimum
        assert np.allclose(record.weights_kl, np.log(25) - record.weight_entropy)
        assert bandit.expected_reward(policy, eval_states) > initial + 1.0


def test_contextual_dual_without_ridge_is_ill_posed_with_more_features_than_episodes():
    """16-D states: 33 features > 25 episodes, so plain feature matching misses the KL bound."""
    kls = {}
    for ridge in (0.0, 1.0):
        reps = REPS(GaussianMLPPolicy(16, seed=0), dual="contextual", ridge=ridge)
        record, _ = train_policy(LinearBandit(16, seed=100), reps, n_iterations=5)
        kls[ridge] = record.weights_kl.to_numpy()
    assert np.abs(kls[0.0] - 0.5).max() > 0.05
    assert np.abs(kls[1.0] - 0.5).max() < KL_TOL


def test_kl_penalty_keeps_the_policy_near_the_old_one():
    """The unregularised weighted ML overfits the MLP to 25 samples (reps.py)."""
    kl = {}
    for penalty in (0.0, 1.0):
        reps = REPS(GaussianMLPPolicy(16, seed=0), dual="contextual", ridge=1.0, kl_penalty=penalty)
        record, _ = train_policy(LinearBandit(16, seed=100), reps, n_iterations=1)
        kl[penalty] = record.kl.iloc[0]
    assert kl[0.0] > 100 and kl[1.0] < 1.0


def test_contextual_weights_kl_recomputed_from_the_solution():
    reps, states, rewards, info, _ = first_update("contextual")
    w = reps_weights(reps.eta, reps.v, rewards, linear_features(states))
    q = w / w.sum()
    kl = float(np.sum(q * np.log(q * len(q))))
    assert kl == pytest.approx(info["weights_kl"], abs=1e-12)
    assert kl <= 0.5 + KL_TOL
    assert info["dual_after"] < info["dual_before"]


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match=r"dual must be one of \('rllab', 'contextual'\)"):
        REPS(GaussianMLPPolicy(2), dual="peters")
    for name, value in (("ridge", -1.0), ("ridge", float("nan")), ("kl_penalty", "1")):
        with pytest.raises(ValueError, match=f"{name} must be a finite number >= 0"):
            REPS(GaussianMLPPolicy(2), **{name: value})
