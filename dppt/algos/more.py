"""Contextual MORE: a quadratic reward model of the recent attempts and its KL-bounded optimum
(beyond the paper; docs/design.md §7, *Contextual MORE*; Abdolmaleki et al. 2015, Tangkaratt et
al. 2017). :class:`ContextualMORE`, one update per iteration:

1. **Model.** Ridge regression (``model_ridge``, constant unpenalised) of the z-scored rewards
   of the last ``history`` iterations on ``R̂(s, d) = -½ dᵀRd + dᵀK ψ(s) + c·φ(s)``,
   ``ψ(s) = [s, 1]``, ``φ(s) = [s, s², 1]``, with ``d = a - μ(s)`` (``centred``) or ``d = a``;
   ``R`` projected to eigenvalues ``≥ min_curvature``.
2. **Closed-form step.** ``π*(d|s) ∝ π_old(d|s) exp(R̂/η)``: precision ``F = Σ⁻¹ + R/η``,
   mean ``F⁻¹(Σ⁻¹d₀(s) + K ψ(s)/η)``; η (Brent's method on log η) makes the mean
   ``KL(π*‖π_old)`` over the window's states equal ``max_kl``. No entropy bound.
3. **Projection.** σ² = diag(F⁻¹); μ(s) fitted to the new means at the window's states by
   ``fit_iterations`` L-BFGS iterations, each dimension weighted by 1/σ².

Defaults (``max_kl=0.15``, ``history=5``, ``model_ridge=10``, ``centred=True``) and the sweep
that fixed them: docs/design.md §7. Diagnostics: ``eta``, ``model_r2`` (in-sample R² on the
window), ``buffer`` (attempts in the window), ``step_kl`` (the step's mean KL before the
projection), plus ``kl`` and ``policy_std``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from scipy.optimize import brentq

from dppt.algos.base import Algorithm
from dppt.policy.baseline import linear_features, ridge_fit
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

LOG_ETA_RANGE = (-12.0, 12.0)  # natural log; the bisection's bracket for η


def context_features(states: np.ndarray) -> np.ndarray:
    """ψ(s) = ``[s, 1]``, on which the model's linear term in the action depends."""
    return np.concatenate([states, np.ones((len(states), 1))], axis=1)


def model_features(states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The quadratic model's features ``[a_i a_j (i ≤ j), a ⊗ ψ(s), s, s², 1]`` per row (the
    constant last, which :func:`~dppt.policy.baseline.ridge_fit` leaves unpenalised)."""
    n, k = actions.shape
    rows, cols = np.triu_indices(k)
    quadratic = (actions[:, :, None] * actions[:, None, :])[:, rows, cols]
    psi = context_features(states)
    linear = (actions[:, :, None] * psi[:, None, :]).reshape(n, -1)
    return np.concatenate([quadratic, linear, linear_features(states)], axis=1)


def unpack_model(coeffs: np.ndarray, n_context: int, action_dim: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(R, K)`` of ``R̂(s, a) = -½ aᵀ R a + aᵀ K [s, 1] + …`` from the ridge coefficients."""
    rows, cols = np.triu_indices(action_dim)
    n_quadratic = len(rows)
    upper = np.zeros((action_dim, action_dim))
    upper[rows, cols] = coeffs[:n_quadratic]
    m = (upper + upper.T) / 2  # a_i a_j's coefficient is split over (i, j) and (j, i)
    k = coeffs[n_quadratic:n_quadratic + action_dim * n_context]
    return -2.0 * m, k.reshape(action_dim, n_context)


class ContextualMORE(Algorithm):
    """Contextual MORE with an MLP policy (see the module docstring)."""

    name = "more"

    def __init__(self, policy: GaussianMLPPolicy, max_kl: float = 0.15, history: int = 5,
                 model_ridge: float = 10.0, min_curvature: float = 1e-3,
                 fit_iterations: int = 50, centred: bool = True) -> None:
        super().__init__(policy)
        if not max_kl > 0 or not min_curvature > 0 or model_ridge < 0:
            raise ValueError(f"max_kl and min_curvature must be > 0 and model_ridge >= 0, got "
                             f"{max_kl!r}, {min_curvature!r}, {model_ridge!r}")
        for name, value in (("history", history), ("fit_iterations", fit_iterations)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.max_kl, self.history, self.model_ridge = max_kl, history, model_ridge
        self.min_curvature, self.fit_iterations = min_curvature, fit_iterations
        self.centred = centred
        self.buffer: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def fit_model(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float]:
        """Step 1: ``(R, K, R²)`` of the quadratic model, ``R`` made positive definite."""
        z = (rewards - rewards.mean()) / (rewards.std() + 1e-8)
        phi = model_features(states, actions)
        coeffs = ridge_fit(phi, z, self.model_ridge)
        r2 = 1.0 - float(np.mean((z - phi @ coeffs) ** 2))
        curvature, gain = unpack_model(coeffs, states.shape[1] + 1, actions.shape[1])
        values, vectors = np.linalg.eigh(curvature)
        curvature = (vectors * np.maximum(values, self.min_curvature)) @ vectors.T
        return curvature, gain, r2

    @staticmethod
    def step(mean: np.ndarray, var: np.ndarray, curvature: np.ndarray, linear: np.ndarray,
             eta: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Step 2 for one η: the new means ``m(s)`` ``[n, k]``, covariance ``F⁻¹`` and the mean
        ``KL(π*‖π_old)`` over the rows, for old means ``mean`` (model coordinates), variances
        ``var`` and ``linear`` = ``K ψ(s)`` per row."""
        cov = np.linalg.inv(np.diag(1.0 / var) + curvature / eta)
        target = (mean / var + linear / eta) @ cov  # cov is symmetric
        gap = target - mean
        k = len(var)
        kl = 0.5 * (np.sum(np.diag(cov) / var) - k + np.mean(np.sum(gap**2 / var, axis=1))
                    + np.sum(np.log(var)) - np.linalg.slogdet(cov)[1])
        return target, cov, float(kl)

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        self.buffer.append((states, actions, rewards))
        s, a, r = (np.concatenate(x) for x in zip(*self.buffer[-self.history:], strict=True))
        mean, var = self.policy.mean_action(s), self.policy.std() ** 2
        offset = mean if self.centred else np.zeros_like(mean)
        curvature, gain, r2 = self.fit_model(s, a - offset, r)
        linear, start = context_features(s) @ gain.T, mean - offset

        def excess_kl(log_eta: float) -> float:
            return self.step(start, var, curvature, linear, float(np.exp(log_eta)))[2] - self.max_kl

        low, high = LOG_ETA_RANGE
        log_eta = low if excess_kl(low) <= 0 else brentq(excess_kl, low, high, xtol=1e-6)
        target, cov, step_kl = self.step(start, var, curvature, linear, float(np.exp(log_eta)))
        self.project(s, target + offset, np.diag(cov))
        return {"eta": float(np.exp(log_eta)), "model_r2": r2, "buffer": len(r),
                "step_kl": step_kl}

    def project(self, states: np.ndarray, target: np.ndarray, var: np.ndarray) -> None:
        """Step 3: σ² ← ``var``; μ(s) fitted to ``target`` at ``states`` (1/σ²-weighted)."""
        with torch.no_grad():
            self.policy.log_std.copy_(self.policy.as_tensor(0.5 * np.log(var)))
        x, y = self.policy.as_tensor(states), self.policy.as_tensor(target)
        weight = self.policy.as_tensor(1.0 / var)
        params = list(self.policy.mean_net.parameters())
        optimiser = torch.optim.LBFGS(params, max_iter=self.fit_iterations,
                                      line_search_fn="strong_wolfe")

        def loss() -> torch.Tensor:
            optimiser.zero_grad()
            value = 0.5 * torch.mean(torch.sum(weight * (self.policy.mean_net(x) - y) ** 2, 1))
            value.backward()
            return value

        optimiser.step(loss)

    def _checkpoint(self) -> dict[str, Any]:
        return {**super()._checkpoint(), "buffer": len(self.buffer)}

    def _rollback(self, checkpoint: dict[str, Any]) -> None:
        super()._rollback(checkpoint)
        del self.buffer[checkpoint["buffer"]:]
