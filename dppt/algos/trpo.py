"""Trust Region Policy Optimization with rllab's defaults (docs/design.md §7; Schulman et al. 2015).

rllab's ``TRPO`` = ``NPO`` + ``ConjugateGradientOptimizer`` with ``PerlmutterHvp``:

1. advantages: z-score of ``r - b(s)`` with the ``LinearFeatureBaseline`` of the previous
   iteration, which is then refit on this batch;
2. surrogate ``L(θ) = mean(π_θ(a|s) / π_old(a|s) · A)``, gradient ``g`` at θ_old;
3. ``x ≈ H⁻¹ g`` by 10 conjugate-gradient iterations, where ``H v`` is the exact Hessian-vector
   product of the mean KL(old‖θ) (double backward, Pearlmutter) plus damping ``1e-5·v``;
4. full step ``sqrt(2δ / (xᵀHx + 1e-8)) · x`` with δ = 0.01, shrunk by 0.8 up to 15 times until
   the surrogate improves **and** mean KL ≤ δ; if no trial passes, the old parameters are put back
   (bit-identical) and the step is reported as rejected.

Diagnostics: ``surrogate_before``, ``surrogate_after``, ``backtracks`` (trials before the accepted
one, or all 15 when rejected), ``accepted``, ``step_size`` (the initial step length), plus the base
class's ``kl`` and ``policy_std``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor, nn

from dppt.algos.base import Algorithm, centered_advantages, gaussian_kl, gaussian_log_prob
from dppt.policy.baseline import make_baseline
from dppt.policy.gaussian_mlp import GaussianMLPPolicy


def conjugate_gradient(hvp: Callable[[Tensor], Tensor], b: Tensor, iters: int = 10) -> Tensor:
    """Approximately solve ``H x = b`` (rllab's ``krylov.cg``, residual tolerance 1e-10)."""
    x = torch.zeros_like(b)
    r, p = b.clone(), b.clone()
    rr = r @ r
    for _ in range(iters):
        if rr < 1e-10:  # also covers b = 0 (e.g. constant rewards: all advantages 0)
            break
        hp = hvp(p)
        alpha = rr / (p @ hp)
        x += alpha * p
        r -= alpha * hp
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


class TRPO(Algorithm):
    """TRPO on the one-step episodes of Algorithm 1 (see the module docstring for the steps)."""

    name = "trpo"

    def __init__(
        self,
        policy: GaussianMLPPolicy,
        max_kl: float = 0.01,
        cg_iters: int = 10,
        damping: float = 1e-5,
        backtrack_ratio: float = 0.8,
        max_backtracks: int = 15,
        baseline: str = "linear",
    ) -> None:
        super().__init__(policy)
        if not max_kl > 0:
            raise ValueError(f"max_kl must be > 0, got {max_kl!r}")
        if not (0 < backtrack_ratio < 1):
            raise ValueError(f"backtrack_ratio must be in (0, 1), got {backtrack_ratio!r}")
        if cg_iters < 1 or max_backtracks < 1:
            raise ValueError(
                f"cg_iters and max_backtracks must be >= 1, got {cg_iters!r}, {max_backtracks!r}"
            )
        self.max_kl, self.cg_iters, self.damping = max_kl, cg_iters, damping
        self.backtrack_ratio, self.max_backtracks = backtrack_ratio, max_backtracks
        self.baseline = make_baseline(baseline)

    def trained_parameters(self) -> list[nn.Parameter]:
        """The parameters the natural-gradient step moves (all of the policy's)."""
        return list(self.policy.parameters())

    def surrogate_and_kl(
        self, s: Tensor, a: Tensor, adv: Tensor, old: tuple[Tensor, Tensor, Tensor]
    ) -> tuple[Tensor, Tensor]:
        """Surrogate ``mean(ratio · A)`` and mean KL(old‖current) at the current parameters."""
        old_mean, old_log_std, old_logp = old
        mean, log_std = self.policy(s)
        ratio = torch.exp(gaussian_log_prob(mean, log_std, a) - old_logp)
        return (ratio * adv).mean(), gaussian_kl(old_mean, old_log_std, mean, log_std).mean()

    def kl_hvp(self, s: Tensor) -> Callable[[Tensor], Tensor]:
        """``v ↦ H v + damping·v``, H the exact Hessian of mean KL(π_current‖π_θ) at θ = current."""
        params = self.trained_parameters()
        with torch.no_grad():
            old_mean, old_log_std = self.policy(s)
        kl = gaussian_kl(old_mean, old_log_std, *self.policy(s)).mean()
        grad_kl = nn.utils.parameters_to_vector(torch.autograd.grad(kl, params, create_graph=True))

        def hvp(v: Tensor) -> Tensor:
            hv = torch.autograd.grad(grad_kl @ v, params, retain_graph=True)
            return nn.utils.parameters_to_vector(hv) + self.damping * v

        return hvp

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        adv = centered_advantages(rewards, self.baseline.predict(states))
        self.baseline.fit(states, rewards)
        return self.step(states, actions, adv)

    def step(self, states: np.ndarray, actions: np.ndarray, adv: np.ndarray) -> dict:
        """Steps 2-4 of the module docstring on the advantages ``adv`` of ``(states, actions)``."""
        s, a, adv = (self.policy.as_tensor(x) for x in (states, actions, adv))
        params = self.trained_parameters()
        with torch.no_grad():
            old = (*self.policy(s), self.policy.log_prob(s, a))

        surrogate, _ = self.surrogate_and_kl(s, a, adv, old)
        loss_grad = nn.utils.parameters_to_vector(torch.autograd.grad(-surrogate, params))
        hvp = self.kl_hvp(s)
        direction = conjugate_gradient(hvp, loss_grad, self.cg_iters)
        step_size = torch.sqrt(2 * self.max_kl / (direction @ hvp(direction) + 1e-8)).item()
        if math.isnan(step_size):  # as rllab
            step_size = 1.0

        theta_old = nn.utils.parameters_to_vector(params).detach().clone()
        surrogate_before = surrogate.item()
        accepted, backtracks, new_surrogate = False, self.max_backtracks, surrogate_before
        with torch.no_grad():
            for n in range(self.max_backtracks):
                step = self.backtrack_ratio**n * step_size * direction
                nn.utils.vector_to_parameters(theta_old - step, params)
                new_surrogate, kl = (x.item() for x in self.surrogate_and_kl(s, a, adv, old))
                if new_surrogate > surrogate_before and kl <= self.max_kl:
                    accepted, backtracks = True, n
                    break
            if not accepted:  # rllab: "Line search condition violated. Rejecting the step!"
                nn.utils.vector_to_parameters(theta_old, params)
                new_surrogate = surrogate_before
        return {
            "surrogate_before": surrogate_before,
            "surrogate_after": new_surrogate,
            "backtracks": backtracks,
            "accepted": accepted,
            "step_size": step_size,
        }
