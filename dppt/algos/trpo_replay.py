"""TRPO that learns from every past attempt (beyond the paper; docs/design.md §7, *Data-efficient
policy search*). :class:`ReplayTRPO` keeps all attempts and differs from faithful TRPO
(:mod:`dppt.algos.trpo`) in three ways:

1. **Value over the history.** ``V(s) = φ(s)·c``, ridge regression (``value_ridge``) of every
   past reward on ``φ(s) = [s, s², 1]``; advantages ``A = r - V(s)``, z-scored over the history.
2. **Off-policy surrogate.** Attempt i, drawn from its iteration's policy β_i, is weighted by
   ``ρᵢ = min(π_old(aᵢ|sᵢ) / β_i(aᵢ|sᵢ), truncation)`` (ACER, Wang et al. 2017):
   ``L(θ) = mean_i π_θ(aᵢ|sᵢ)/π_old(aᵢ|sᵢ) · ρᵢ Aᵢ``; TRPO's step and line search
   (``TRPO.step``) bound the mean KL over the history's states by ``max_kl``.
3. **σ by covariance adaptation** (``std_rule="cma"``, PPO-CMA, Hämäläinen et al. 2020): before
   the step, σ² per action dimension is the A-weighted spread of the positive-advantage actions
   of the last ``std_history`` iterations around the current mean, and the step moves μ only;
   ``std_rule="trust_region"`` lets the step move σ too, as faithful TRPO.

Defaults (``max_kl=0.1``, ``value_ridge=1``, ``truncation=1``, ``std_rule="cma"``,
``std_history=3``) and the sweep that fixed them: docs/design.md §7. Diagnostics: TRPO's, plus
``buffer`` (attempts used) and ``effective_attempts`` (``(Σρ)² / Σρ²``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from dppt.algos.trpo import TRPO
from dppt.policy.baseline import linear_features, ridge_fit
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

STD_RULES = ("cma", "trust_region")


class ReplayTRPO(TRPO):
    """TRPO over the whole history of attempts (see the module docstring)."""

    name = "trpo_replay"

    def __init__(self, policy: GaussianMLPPolicy, max_kl: float = 0.1, value_ridge: float = 1.0,
                 truncation: float = 1.0, std_rule: str = "cma", std_history: int = 3,
                 **trpo_kwargs: Any) -> None:
        super().__init__(policy, max_kl=max_kl, **trpo_kwargs)
        if value_ridge < 0 or not truncation > 0:
            raise ValueError(f"value_ridge must be >= 0 and truncation > 0, got "
                             f"{value_ridge!r}, {truncation!r}")
        if std_rule not in STD_RULES:
            raise ValueError(f"std_rule must be one of {STD_RULES}, got {std_rule!r}")
        if not isinstance(std_history, int) or std_history < 1:
            raise ValueError(f"std_history must be a positive integer, got {std_history!r}")
        self.value_ridge, self.truncation = value_ridge, truncation
        self.std_rule, self.std_history = std_rule, std_history
        self.buffer: list[tuple[np.ndarray, ...]] = []

    def trained_parameters(self) -> list[nn.Parameter]:
        if self.std_rule == "cma":  # σ is set by adapt_std, the step moves μ only
            return list(self.policy.mean_net.parameters())
        return super().trained_parameters()

    def log_prob(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``log π(a|s)`` under the current policy, as numpy."""
        with torch.no_grad():
            s, a = self.policy.as_tensor(states), self.policy.as_tensor(actions)
            return self.policy.log_prob(s, a).numpy()

    def adapt_std(self, states: np.ndarray, actions: np.ndarray, adv: np.ndarray) -> None:
        """PPO-CMA's variance: the A-weighted spread of the positive-advantage actions around
        the current mean, per action dimension (kept when no advantage is positive)."""
        w = np.maximum(adv, 0.0)
        if not w.sum() > 0:
            return
        gap = actions - self.policy.mean_action(states)
        var = (w[:, None] * gap**2).sum(axis=0) / w.sum()
        with torch.no_grad():
            self.policy.log_std.copy_(self.policy.as_tensor(0.5 * np.log(var + 1e-12)))

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        self.buffer.append((states, actions, rewards, self.log_prob(states, actions)))
        s, a, r, logp_behaviour = (np.concatenate(x) for x in zip(*self.buffer, strict=True))
        phi = linear_features(s)
        adv = r - phi @ ridge_fit(phi, r, self.value_ridge)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        if self.std_rule == "cma":
            recent = sum(len(batch[0]) for batch in self.buffer[-self.std_history:])
            self.adapt_std(s[-recent:], a[-recent:], adv[-recent:])
        rho = np.minimum(np.exp(self.log_prob(s, a) - logp_behaviour), self.truncation)
        info = self.step(s, a, rho * adv)
        return {**info, "buffer": len(r),
                "effective_attempts": float(rho.sum() ** 2 / (rho**2).sum())}

    def _checkpoint(self) -> dict[str, Any]:
        return {**super()._checkpoint(), "buffer": len(self.buffer)}

    def _rollback(self, checkpoint: dict[str, Any]) -> None:
        super()._rollback(checkpoint)
        del self.buffer[checkpoint["buffer"]:]
