"""Relative Entropy Policy Search with rllab's defaults (docs/design.md §7; Peters et al. 2010).

Each update solves, by scipy's L-BFGS-B (``max_opt_itr`` iterations, one OpenBLAS thread), the
**dual** over ``η ≥ 1e-8`` and ``v`` (η₀ = ``eta0``, v₀ ~ U[0, 1), warm-started), with
``δᵢ = rᵢ - v·φ(sᵢ)`` and ``φ(s) = [clip(s, ±10), clip(s, ±10)², 1]``::

    rllab:      g(η, v) = η ε + η log mean_i exp(δᵢ / η)  (+ (ridge/2)‖v‖²)
    contextual: the same + v·mean_i φ(sᵢ)

then the **policy** over all its parameters: minimise ``-mean_i wᵢ log π(aᵢ|sᵢ)``,
``wᵢ = exp(δᵢ/η - max_j δⱼ/η)``, or with ``kl_penalty = α > 0``
``-Σ_i qᵢ log π(aᵢ|sᵢ) + α mean_i KL(π_old‖π)``, ``q = w / Σw``.

``dual="rllab"`` (default, *faithful*) is unbounded below for one-step episodes;
``CORRECTED["reps"]`` is ``dual="contextual", ridge=1, kl_penalty=1`` (docs/design.md §7,
*Faithful and corrected variants*; measurements in docs/decisions.md, *REPS*). Diagnostics:
``eta``, ``dual_before``/``dual_after``, ``v_norm``, ``weight_entropy`` (nats), ``weights_kl``
(``KL(q‖uniform)``), ``loss_before``/``loss_after`` (M-step loss), ``kl``, ``policy_std``.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize
import torch
from torch import nn

from dppt.algos.base import Algorithm, gaussian_kl, single_threaded_scipy_blas
from dppt.policy.baseline import linear_features
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

DUALS = ("rllab", "contextual")


def reps_dual(
    x: np.ndarray,
    rewards: np.ndarray,
    features: np.ndarray,
    epsilon: float,
    contextual: bool,
    ridge: float = 0.0,
) -> tuple[float, np.ndarray]:
    """The dual ``g(η, v)`` at ``x = [η, v...]`` and its analytic gradient (module docstring)."""
    eta, v = x[0], x[1:]
    delta = rewards - features @ v
    z = delta / eta
    z_max = z.max()
    w = np.exp(z - z_max)
    q = w / w.sum()
    log_mean = np.log(w.mean()) + z_max
    value = eta * epsilon + eta * log_mean
    grad_eta = epsilon + log_mean - q @ z  # = ε - KL(q‖uniform)
    grad_v = -q @ features
    if contextual:
        phi_mean = features.mean(axis=0)
        value += v @ phi_mean
        grad_v = grad_v + phi_mean
    if ridge:
        value += 0.5 * ridge * (v @ v)
        grad_v = grad_v + ridge * v
    return float(value), np.concatenate([[grad_eta], grad_v])


def reps_weights(
    eta: float, v: np.ndarray, rewards: np.ndarray, features: np.ndarray
) -> np.ndarray:
    """rllab's sample weights ``exp(δ/η - max δ/η)`` with ``δ = r - v·φ(s)`` (largest weight 1)."""
    z = (rewards - features @ v) / eta
    return np.exp(z - z.max())


class REPS(Algorithm):
    """REPS with the ``dual``, a ``ridge`` on v and a ``kl_penalty`` M-step (defaults: rllab)."""

    name = "reps"

    def __init__(
        self,
        policy: GaussianMLPPolicy,
        epsilon: float = 0.5,
        dual: str = "rllab",
        eta0: float = 15.0,
        max_opt_itr: int = 50,
        seed: int = 0,
        ridge: float = 0.0,
        kl_penalty: float = 0.0,
    ) -> None:
        super().__init__(policy)
        if dual not in DUALS:
            raise ValueError(f"dual must be one of {DUALS}, got {dual!r}")
        for name, value in (("ridge", ridge), ("kl_penalty", kl_penalty)):
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not epsilon > 0 or not eta0 > 0:
            raise ValueError(f"epsilon and eta0 must be > 0, got {epsilon!r}, {eta0!r}")
        self.epsilon, self.dual, self.max_opt_itr = epsilon, dual, max_opt_itr
        self.ridge, self.kl_penalty = float(ridge), float(kl_penalty)
        self.eta = float(eta0)
        # rllab: np.random.rand(2·obs_dim + 4); its three time features are 0 here (one step).
        self.v = np.random.default_rng(seed).random(2 * policy.state_dim + 1)

    def dual_value(
        self, x: np.ndarray, rewards: np.ndarray, features: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """This REPS' dual and gradient at ``x = [η, v...]`` (:func:`reps_dual`)."""
        contextual = self.dual == "contextual"
        return reps_dual(x, rewards, features, self.epsilon, contextual, self.ridge)

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        with single_threaded_scipy_blas():
            return self._solve(states, actions, rewards)

    def _solve(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        # 1. dual over (η, v), warm-started
        phi = linear_features(states)
        x0 = np.concatenate([[self.eta], self.v])
        dual_before = self.dual_value(x0, rewards, phi)[0]
        bounds = [(1e-8, None)] + [(None, None)] * len(self.v)
        res = scipy.optimize.minimize(
            self.dual_value,
            x0,
            args=(rewards, phi),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": self.max_opt_itr},
        )
        eta, v = float(res.x[0]), res.x[1:]
        weights = reps_weights(eta, v, rewards, phi)
        q = weights / weights.sum()
        entropy = float(-(q[q > 0] * np.log(q[q > 0])).sum())

        # 2. weighted maximum likelihood over all policy parameters
        s, a, w = (self.policy.as_tensor(x) for x in (states, actions, weights))
        params = list(self.policy.parameters())
        if self.kl_penalty:
            with torch.no_grad():
                old_mean, old_log_std = self.policy(s)
            q_t = self.policy.as_tensor(q)

        def loss_and_grad(flat: np.ndarray) -> tuple[float, np.ndarray]:
            self.policy.set_flat(flat)
            if self.kl_penalty:
                kl = gaussian_kl(old_mean, old_log_std, *self.policy(s)).mean()
                loss = -(self.policy.log_prob(s, a) * q_t).sum() + self.kl_penalty * kl
            else:
                loss = -(self.policy.log_prob(s, a) * w).mean()
            grad = nn.utils.parameters_to_vector(torch.autograd.grad(loss, params))
            return loss.item(), grad.numpy().astype(np.float64)

        theta0 = self.policy.get_flat()
        loss_before = loss_and_grad(theta0)[0]
        res_pi = scipy.optimize.minimize(
            loss_and_grad,
            theta0,
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": self.max_opt_itr},
        )
        self.policy.set_flat(res_pi.x)
        if np.all(np.isfinite(res.x)):
            self.eta, self.v = eta, v
        return {
            "eta": eta,
            "dual_before": dual_before,
            "dual_after": float(res.fun),
            "v_norm": float(np.linalg.norm(v)),
            "weight_entropy": entropy,
            "weights_kl": float(np.log(len(q)) - entropy),
            "loss_before": loss_before,
            "loss_after": float(res_pi.fun),
        }

    def _checkpoint(self) -> dict:
        return {**super()._checkpoint(), "eta": self.eta, "v": self.v.copy()}

    def _rollback(self, checkpoint: dict) -> None:
        super()._rollback(checkpoint)
        self.eta, self.v = checkpoint["eta"], checkpoint["v"]
