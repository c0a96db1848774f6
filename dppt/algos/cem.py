"""Cross-entropy method over all policy parameters with rllab's defaults (docs/design.md §7).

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

Variants:

- defaults (*faithful*): with the paper's 25 episodes per iteration ``int(0.05 · 25) = 1``, so a
  **single elite** is kept, ``s`` collapses to exactly 0 after the first iteration and the search
  is a random walk of the best single noisy episode with only the decaying extra std: CEM's
  "unstable performance" (paper Fig. 5, Table I: -1.12). Its unit std on *every* parameter of the
  (32, 32) MLP also gives output weights of std ≥ 1 over 32 hidden units, i.e. μ(s) of std ≈ 6–8
  per action dimension: on the bandit it ends at -2.3e3 (2-D) and -3.2e3 (16-D states, mean of
  12 seeds) against the initial -10; ``min_elites=5`` alone still ends at -1.2e3 and -1.4e3.
- ``CORRECTED["cem"]`` in :mod:`dppt.algos` (*corrected*): ``min_elites=10, search="output",
  extra_std=0.5``.

  - ``min_elites``: ``n_elites = max(min_elites, int(0.05 · n))``, so the elite std estimates a
    real spread and never collapses; 10 of 25 (40 %) because each sample is ranked by one noisy
    episode, and averaging more elites cuts that noise in the new mean.
  - ``search="output"``: only the log-std and the output layer are searched, the output layer's
    std scaled by ``1/sqrt(fan_in)`` (:func:`search_scale`). The output layer is linear in the
    fixed random hidden features and starts at zero (the N(0, I) prior), so this keeps rllab's
    unit std as a perturbation of μ(s) of order 1 instead of 6–8, and leaves the 1.1k–1.6k hidden
    parameters out, which 375 one-episode evaluations cannot search.
  - ``extra_std=0.5``: the extra noise that stops the elite std shrinking, at half rllab's 1;
    with 1 its cost (on top of ``init_std = 1``) outweighs the gain on 16-D states (measured).

  On the bandit (tests/test_cem.py, 12 seeds) it improves the initial policy's expected reward
  in every seed, by 5.6 (worst 3.1) for 2-D and 3.1 (worst 1.9) for 16-D states.

Diagnostics: ``n_elites``, ``elite_std`` (mean of s), ``sample_std`` (mean std the next iteration
samples with), ``elite_reward`` (mean reward of the elites), plus ``kl`` and ``policy_std``.
"""

from __future__ import annotations

import numpy as np

from dppt.algos.base import Algorithm
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

SEARCHES = ("all", "output")


def search_scale(policy: GaussianMLPPolicy, search: str) -> np.ndarray:
    """Per-entry factor on the search std over the flat parameter vector (0: not searched).

    ``"all"``: 1 everywhere (rllab). ``"output"``: 1 on the log-std, ``1/sqrt(fan_in)`` on the
    output layer's weights and biases, 0 on the hidden layers.
    """
    if search == "all":
        return np.ones(policy.n_params)
    out = policy.mean_net[-1]
    scale = np.zeros(policy.n_params)
    scale[: policy.action_dim] = 1.0  # log_std comes first
    n_out = out.weight.numel() + out.bias.numel()
    scale[policy.n_params - n_out :] = 1.0 / np.sqrt(out.in_features)  # output layer last
    return scale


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
        search: str = "all",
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
        if search not in SEARCHES:
            raise ValueError(f"search must be one of {SEARCHES}, got {search!r}")
        self.best_frac, self.min_elites, self.search = best_frac, min_elites, search
        self.extra_std, self.extra_decay_time = extra_std, extra_decay_time
        self.scale = search_scale(policy, search)
        self.std = np.full(policy.n_params, float(init_std)) * self.scale
        self.iteration = 0
        self.samples: np.ndarray | None = None

    def sample_std(self) -> np.ndarray:
        extra_var = self.extra_std**2 * max(1.0 - self.iteration / self.extra_decay_time, 0.0)
        return np.sqrt(self.std**2 + extra_var * self.scale**2)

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
        # entries outside the search keep their exact value and zero std (means of copies round)
        self.policy.set_flat(np.where(self.scale > 0, elites.mean(axis=0), self.policy.get_flat()))
        self.std = np.where(self.scale > 0, elites.std(axis=0), 0.0)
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
