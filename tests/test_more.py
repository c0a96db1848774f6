"""Contextual MORE (dppt.algos.more; docs/design.md §7): the model, the closed-form step, the
window and the errors (the bandit: tests/test_algorithms.py)."""

import numpy as np
import pytest

from dppt.algos import ContextualMORE, make_algorithm
from dppt.algos.more import model_features, unpack_model
from dppt.policy import GaussianMLPPolicy, LinearBandit
from dppt.policy.baseline import linear_features


def quadratic_problem(rng, n=400, state_dim=3, action_dim=4):
    """A reward exactly of the model's form, and its curvature and gain."""
    root = rng.standard_normal((action_dim, action_dim))
    curvature = root @ root.T + np.eye(action_dim)
    gain = rng.standard_normal((action_dim, state_dim + 1))
    c = rng.standard_normal(2 * state_dim + 1)
    s, a = rng.standard_normal((n, state_dim)), rng.standard_normal((n, action_dim))
    psi = np.concatenate([s, np.ones((n, 1))], axis=1)
    r = (-0.5 * np.einsum("ni,ij,nj->n", a, curvature, a) + np.sum(a * (psi @ gain.T), 1)
         + linear_features(s) @ c)
    return s, a, r, curvature, gain


def test_the_model_recovers_a_quadratic_reward_up_to_the_reward_scale():
    s, a, r, curvature, gain = quadratic_problem(np.random.default_rng(0))
    assert model_features(s, a).shape == (400, 10 + 4 * 4 + 7)
    algo = ContextualMORE(GaussianMLPPolicy(3, 4), model_ridge=0.0)
    fitted_curvature, fitted_gain, r2 = algo.fit_model(s, a, r)
    scale = r.std() + 1e-8  # the model is fitted to z-scored rewards
    np.testing.assert_allclose(fitted_curvature * scale, curvature, atol=1e-6)
    np.testing.assert_allclose(fitted_gain * scale, gain, atol=1e-6)
    assert r2 == pytest.approx(1.0)
    # a convex direction is projected to the smallest curvature allowed
    upper = np.zeros(10)
    upper[0] = 2.0  # +2 a_0²: R[0, 0] = -4
    projected, _, _ = algo.fit_model(s, a, model_features(s, a)[:, :10] @ upper)
    assert np.linalg.eigvalsh(projected).min() >= algo.min_curvature - 1e-12
    assert unpack_model(np.r_[upper, np.zeros(30)], 4, 4)[0][0, 0] == -4.0


def test_the_closed_form_step_is_the_tilted_gaussian_and_its_kl():
    # π*(d) ∝ N(d; m₀, Σ) exp((-½ dᵀRd + dᵀq)/η), checked by quadrature on a 2-D grid
    mean, var = np.array([[0.3, -0.2]]), np.array([0.5, 1.2])
    curvature, linear, eta = np.array([[2.0, 0.6], [0.6, 1.0]]), np.array([[0.8, -0.5]]), 0.7
    target, cov, kl = ContextualMORE.step(mean, var, curvature, linear, eta)
    grid = np.linspace(-8, 8, 801)
    d = np.stack(np.meshgrid(grid, grid, indexing="ij"), -1).reshape(-1, 2)
    log_old = -0.5 * np.sum((d - mean) ** 2 / var, 1) - 0.5 * np.log(4 * np.pi**2 * var.prod())
    log_new = log_old + (-0.5 * np.einsum("ni,ij,nj->n", d, curvature, d) + d @ linear[0]) / eta
    w = np.exp(log_new - log_new.max())
    w /= w.sum()
    np.testing.assert_allclose(target[0], w @ d, atol=1e-6)
    gap = d - w @ d
    np.testing.assert_allclose(cov, (w[:, None] * gap).T @ gap, atol=1e-6)
    log_new_normalised = np.log(w + 1e-300) - np.log(grid[1] - grid[0]) * 2
    assert kl == pytest.approx(np.sum(w * (log_new_normalised - log_old)), abs=1e-5)


def test_update_spends_the_kl_bound_keeps_a_window_and_sets_sigma():
    algo = ContextualMORE(GaussianMLPPolicy(16, seed=0), history=2, max_kl=0.15)
    bandit, rng = LinearBandit(16, seed=0), np.random.default_rng(0)
    for k in range(1, 5):
        states = bandit.reset(12, rng)
        actions = algo.act(states, rng)
        info = algo.update(states, actions, bandit.step(actions))
        assert info["buffer"] == 12 * min(k, 2)  # only the last `history` iterations
        assert info["step_kl"] == pytest.approx(0.15, abs=1e-4)
        assert 0.0 < info["kl"] < 1.0  # the fitted MLP lands near the closed-form step
    assert len(algo.buffer) == 4
    assert np.all(algo.policy.std() < 1.0)  # σ² = diag F⁻¹ shrinks with a curved model


def test_plus_defaults_and_bad_arguments():
    more = make_algorithm("more", GaussianMLPPolicy(2))
    assert (more.max_kl, more.history, more.model_ridge, more.centred) == (0.15, 5, 10.0, True)
    policy = GaussianMLPPolicy(2)
    with pytest.raises(ValueError, match="max_kl and min_curvature must be > 0"):
        ContextualMORE(policy, max_kl=0.0)
    with pytest.raises(ValueError, match="model_ridge >= 0"):
        ContextualMORE(policy, model_ridge=-1.0)
    with pytest.raises(ValueError, match="history must be a positive integer"):
        ContextualMORE(policy, history=0)
    with pytest.raises(ValueError, match="fit_iterations must be a positive integer"):
        ContextualMORE(policy, fit_iterations=2.5)
