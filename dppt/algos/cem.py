"""Cross-entropy method over all policy parameters with rllab's defaults (SPEC §7).

rllab's ``CEM`` searches the flat parameter vector θ of the policy (hidden and output layers and
the log-std) with a diagonal Gaussian ``N(m, diag s²)``, ``m₀`` = the initial policy, ``s₀ = 1``.
Iteration k:

1. sample one θᵢ per episode with std ``sqrt(s² + extra_std² · max(1 - k/100, 0))``
   (``extra_std = 1`` decaying linearly over ``extra_decay_time = 100`` iterations);
2. run **one stochastic episode** per θᵢ (the action is sampled from π_θᵢ(·|s));
3. keep the ``n_elites = max(1, int(0.05 · n))`` best, set ``m`` = their mean and ``s`` = their
   (population) std, and the policy's parameters to ``m``.

rllab sets the policy to the best sample; with one elite that is ``m`` itself, and with more
elites we use their mean, the usual CEM estimate.

Variants (``min_elites=``):

- ``None`` (default, *faithful*): with the paper's 25 episodes per iteration
  ``int(0.05 · 25) = 1``, so a **single elite** is kept, ``s`` collapses to exactly 0 after the
  first iteration and the search is a random walk of the best single noisy episode with only
  the decaying extra std: CEM's "unstable performance" (paper Fig. 5, Table I: -1.12).
- an int, e.g. 5 (*corrected*, ``CORRECTED["cem"]`` in :mod:`dppt.algos`): ``n_elites =
  max(min_elites, int(0.05 · n))``, so the elite std estimates a real spread and never collapses.

``min_elites`` fixes the collapse, not rllab's noise scale: a unit std on *every* parameter of a
(32, 32) MLP (about 1.3k parameters for 2-D states) gives output weights of std ≥ 1 over 32 hidden
units, i.e. μ(s) of std ≈ 6–8 per action dimension, so even the first iteration scores far below
the N(0, I) initial policy, on the bandit and on any task whose good actions lie in the VAE prior.
``init_std=0.1, extra_std=0`` keeps the samples near the prior, but 375 episodes are too few for
parameter-space search in 1.3k dimensions either way. Both are kept visible (SPEC §7).

Diagnostics: ``n_elites``, ``elite_std`` (mean of s), ``sample_std`` (mean std the next iteration
samples with), ``elite_reward`` (mean reward of the elites), plus ``kl`` and ``policy_std``.
"""

from __future__ import annotations

import numpy as np

from dppt.algos.base import Algorithm
from dppt.policy.gaussian_mlp import GaussianMLPPolicy


class CEM(Algorithm):
    """CEM in parameter space; ``act`` draws one parameter vector per episode."""

    name = "cem"

    def __init__(
        self,
        policy: GaussianMLPPolicy,
        init_std: float = 1.0,
        best_frac: float = 0.05,
        extra_std: float = 1.0,
        extra_decay_time: int = 100,
        min_elites: int | None = None,
    ) -> None:
        super().__init__(policy)
        if min_elites is not None and (not isinstance(min_elites, int) or min_elites < 1):
            raise ValueError(f"min_elites must be None or a positive int, got {min_elites!r}")
        if not (0 < best_frac <= 1):
            raise ValueError(f"best_frac must be in (0, 1], got {best_frac!r}")
        if init_std < 0 or extra_std < 0 or extra_decay_time <= 0:
            raise ValueError(
                "init_std and extra_std must be >= 0 and extra_decay_time > 0, got "
                f"{init_std!r}, {extra_std!r}, {extra_decay_time!r}"
            )
        self.best_frac, self.min_elites = best_frac, min_elites
        self.extra_std, self.extra_decay_time = extra_std, extra_decay_time
        self.std = np.full(policy.n_params, float(init_std))
        self.iteration = 0
        self.samples: np.ndarray | None = None

    def sample_std(self) -> np.ndarray:
        extra_var = self.extra_std**2 * max(1.0 - self.iteration / self.extra_decay_time, 0.0)
        return np.sqrt(self.std**2 + extra_var)

    def n_elites(self, n: int) -> int:
        k = max(1, int(n * self.best_frac))
        return min(n, k if self.min_elites is None else max(self.min_elites, k))

    def act(self, states: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One parameter sample per episode, then one stochastic action from each."""
        states = np.asarray(states, dtype=np.float64)
        mean = self.policy.get_flat()
        self.samples = mean + self.sample_std() * rng.standard_normal((len(states), mean.size))
        actions = []
        for theta, s in zip(self.samples, states, strict=True):
            self.policy.set_flat(theta)
            actions.append(self.policy.sample(s, rng))
        self.policy.set_flat(mean)
        return np.array(actions)

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        if self.samples is None or len(self.samples) != len(rewards):
            raise ValueError(
                "CEM.update needs the batch proposed by CEM.act: call act(states, rng) for these "
                f"{len(rewards)} episodes first"
            )
        k = self.n_elites(len(rewards))
        best = np.argsort(-rewards, kind="stable")[:k]
        elites = self.samples[best]
        self.samples = None
        self.policy.set_flat(elites.mean(axis=0))
        self.std = elites.std(axis=0)
        self.iteration += 1
        return {
            "n_elites": k,
            "elite_std": float(self.std.mean()),
            "sample_std": float(self.sample_std().mean()),
            "elite_reward": float(rewards[best].mean()),
        }

    def _checkpoint(self) -> dict:
        return {**super()._checkpoint(), "std": self.std.copy(), "iteration": self.iteration}

    def _rollback(self, checkpoint: dict) -> None:
        super()._rollback(checkpoint)
        self.std, self.iteration = checkpoint["std"], checkpoint["iteration"]
