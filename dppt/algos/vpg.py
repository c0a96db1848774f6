"""Vanilla policy gradient (REINFORCE with a baseline) with rllab's defaults (docs/design.md §7).

rllab's ``VPG``: surrogate ``-mean(log π(a|s) · A)`` with the z-scored advantages of the shared
``LinearFeatureBaseline`` (fit after the advantages), optimised by ``FirstOrderOptimizer`` with
Lasagne's Adam, ``learning_rate=1e-3``, ``max_epochs=1`` and the whole batch as one minibatch: that
is **one Adam step per iteration**, with the Adam moments kept across iterations. No entropy bonus.

With 15 iterations this moves each parameter by at most about 15 × 1e-3, which is why VPG barely
learns at its faithful default (paper Table I: 0.03). torch's Adam differs from Lasagne's only in
where ε enters the denominator (ε·sqrt(1-β₂ᵗ) vs ε), negligible at ε = 1e-8.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from dppt.algos.base import Algorithm, centered_advantages
from dppt.policy.baseline import make_baseline
from dppt.policy.gaussian_mlp import GaussianMLPPolicy


class VPG(Algorithm):
    """One full-batch Adam step on the REINFORCE surrogate per iteration."""

    name = "vpg"

    def __init__(self, policy: GaussianMLPPolicy, learning_rate: float = 1e-3,
                 baseline: str = "linear") -> None:
        super().__init__(policy)
        if not learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
        self.learning_rate = learning_rate
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=learning_rate)
        self.baseline = make_baseline(baseline)

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        adv = centered_advantages(rewards, self.baseline.predict(states))
        self.baseline.fit(states, rewards)
        s, a, adv = (self.policy.as_tensor(x) for x in (states, actions, adv))
        loss = -(self.policy.log_prob(s, a) * adv).mean()
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = torch.cat([p.grad.reshape(-1) for p in self.policy.parameters()]).norm()
        self.optimizer.step()
        with torch.no_grad():
            loss_after = -(self.policy.log_prob(s, a) * adv).mean()
        return {
            "loss_before": loss.item(),
            "loss_after": loss_after.item(),
            "grad_norm": grad_norm.item(),
        }

    def _checkpoint(self) -> dict:
        return {**super()._checkpoint(), "adam": copy.deepcopy(self.optimizer.state_dict())}

    def _rollback(self, checkpoint: dict) -> None:
        super()._rollback(checkpoint)
        self.optimizer.load_state_dict(checkpoint["adam"])
