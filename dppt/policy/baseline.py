"""rllab's ``LinearFeatureBaseline`` for one-step episodes (docs/design.md §7).

``b(s) = φ(s)·c`` with ``φ(s) = [clip(s, ±10), clip(s, ±10)², 1]``. rllab also appends the time
features ``t/100, (t/100)², (t/100)³``; every episode here has a single step (t = 0), so those
columns are identically zero, get zero coefficients under the ridge, and are left out.

``c`` is the ridge solution with coefficient 1e-5, multiplied by 10 (up to 5 times) while the
solve returns NaN, exactly as rllab. Before the first ``fit`` the baseline predicts 0. Callers fit
it **after** computing the advantages of a batch, so iteration k uses the fit of iteration k-1.
"""

from __future__ import annotations

import numpy as np


def linear_features(states: np.ndarray) -> np.ndarray:
    """``[clip(s, ±10), clip(s, ±10)², 1]``, shape ``[n, 2·state_dim + 1]``."""
    s = np.clip(np.asarray(states, dtype=np.float64), -10.0, 10.0)
    return np.concatenate([s, s**2, np.ones((len(s), 1))], axis=1)


def ridge_fit(features: np.ndarray, targets: np.ndarray, ridge: float) -> np.ndarray:
    """Coefficients ``c`` minimising ``‖F c - y‖² + ridge ‖c_{:-1}‖²``: a ridge that leaves the
    last (constant) feature of :func:`linear_features` unpenalised (up to 1e-10, which keeps
    the solve well-posed), for the value fit of ``dppt.algos.trpo_replay`` over every past
    attempt."""
    penalty = ridge * np.eye(features.shape[1])
    penalty[-1, -1] = 1e-10
    return np.linalg.solve(features.T @ features + penalty, features.T @ np.asarray(targets))


class LinearFeatureBaseline:
    """Ridge regression of episode returns on :func:`linear_features` (rllab defaults)."""

    def __init__(self, reg_coeff: float = 1e-5) -> None:
        self.reg_coeff = reg_coeff
        self.coeffs: np.ndarray | None = None

    def fit(self, states: np.ndarray, returns: np.ndarray) -> None:
        phi = linear_features(states)
        returns = np.asarray(returns, dtype=np.float64)
        reg = self.reg_coeff
        for _ in range(5):
            a = phi.T @ phi + reg * np.eye(phi.shape[1])
            self.coeffs = np.linalg.lstsq(a, phi.T @ returns, rcond=None)[0]
            if not np.any(np.isnan(self.coeffs)):
                break
            reg *= 10

    def predict(self, states: np.ndarray) -> np.ndarray:
        if self.coeffs is None:
            return np.zeros(len(states))
        return linear_features(states) @ self.coeffs


class NoBaseline:
    """No baseline: ``b(s) = 0``, the advantage is the (centred) return itself (an ablation)."""

    def fit(self, states: np.ndarray, returns: np.ndarray) -> None:
        pass

    def predict(self, states: np.ndarray) -> np.ndarray:
        return np.zeros(len(states))


BASELINES = {"linear": LinearFeatureBaseline, "none": NoBaseline}


def make_baseline(name: str) -> LinearFeatureBaseline | NoBaseline:
    """The baseline called ``name`` (``linear``: rllab's default; ``none``)."""
    if name not in BASELINES:
        raise ValueError(f"baseline must be one of {tuple(BASELINES)}, got {name!r}")
    return BASELINES[name]()
