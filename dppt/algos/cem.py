"""Cross-entropy method over the flat policy parameters, rllab defaults (docs/design.md §7).

:class:`CEM` searches θ (``GaussianMLPPolicy.get_flat``) with a diagonal Gaussian
``N(m, diag s²)``, ``m₀`` the initial policy, ``s₀ = init_std``. Iteration k: ``act`` samples
one θᵢ per episode with std ``sqrt(s² + extra_std² · max(1 - k/extra_decay_time, 0))`` and
draws one stochastic action from each π_θᵢ; ``update`` keeps the
``n_elites = max(min_elites or 1, int(best_frac · n))`` best, sets ``m`` (and the policy) to
their mean and ``s`` to their population std.

Defaults are rllab's (the *faithful* variant; with 25 episodes a single elite, docs/design.md
§7, *Faithful and corrected variants*). ``CORRECTED["cem"]`` in :mod:`dppt.algos`
(``min_elites=10, search="output", extra_std=0.5``) is the corrected variant; ``search``
chooses the searched entries (:func:`search_scale`). Why each value: docs/decisions.md, *CEM*.

``update`` needs the batch proposed by the preceding ``act``. Diagnostics: ``n_elites``,
``elite_std`` (mean of s), ``sample_std`` (mean std of the next samples), ``elite_reward``
(mean reward of the elites), plus ``kl`` and ``policy_std``.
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
