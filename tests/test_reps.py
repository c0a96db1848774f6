"""REPS (SPEC §7): dual gradient, KL bound of the contextual weights, the faithful dual's flaw."""

import numpy as np
import pytest

from dppt.algos import REPS
from dppt.algos.reps import reps_dual, reps_weights
from dppt.policy import GaussianMLPPolicy, LinearBandit, linear_features, train_policy

SEEDS = range(5)
KL_TOL = 1e-3  # L-BFGS-B stops at |∂g/∂η| = |ε - KL| ≤ 1e-5 when it converges; we allow 1e-3


def first_update(dual, state_dim=2, seed=0):
    bandit, rng = LinearBandit(state_dim, seed=100 + seed), np.random.default_rng(seed)
    reps = REPS(GaussianMLPPolicy(state_dim, seed=seed), dual=dual, seed=seed)
    states = bandit.reset(25, rng)
    actions = reps.act(states, rng)
    rewards = bandit.step(actions)
    return reps, states, rewards, reps.update(states, actions, rewards), rng


@pytest.mark.parametrize("contextual", [False, True])
def test_dual_gradient_matches_finite_differences(contextual):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(25, 2))
    features, rewards = linear_features(states), -rng.exponential(5.0, size=25)
    for _ in range(5):
        x = np.concatenate([[rng.uniform(0.5, 20)], rng.normal(size=features.shape[1])])
        _, grad = reps_dual(x, rewards, features, 0.5, contextual)
        h = 1e-6
        fd = np.array(
            [
                (
                    reps_dual(x + h * e, rewards, features, 0.5, contextual)[0]
                    - reps_dual(x - h * e, rewards, features, 0.5, contextual)[0]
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


@pytest.mark.parametrize("seed", SEEDS)
def test_contextual_reps_weights_respect_the_kl_bound_and_improve_the_bandit(seed):
    bandit = LinearBandit(2, seed=100 + seed)
    reps = REPS(GaussianMLPPolicy(2, seed=seed), dual="contextual", seed=seed)
    record, _ = train_policy(bandit, reps, seed=seed)
    assert (record.weights_kl <= 0.5 + KL_TOL).all()
    assert (record.weights_kl >= 0.5 - KL_TOL).all()  # the bound is active at the optimum
    assert np.allclose(record.weights_kl, np.log(25) - record.weight_entropy)
    assert record.mean_reward.iloc[-3:].mean() > record.mean_reward.iloc[0] + 1.0


def test_contextual_weights_kl_recomputed_from_the_solution():
    reps, states, rewards, info, _ = first_update("contextual")
    w = reps_weights(reps.eta, reps.v, rewards, linear_features(states))
    q = w / w.sum()
    kl = float(np.sum(q * np.log(q * len(q))))
    assert kl == pytest.approx(info["weights_kl"], abs=1e-12)
    assert kl <= 0.5 + KL_TOL
    assert info["dual_after"] < info["dual_before"]


def test_bad_dual_name_is_rejected():
    with pytest.raises(ValueError, match=r"dual must be one of \('rllab', 'contextual'\)"):
        REPS(GaussianMLPPolicy(2), dual="peters")
