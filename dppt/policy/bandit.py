"""A synthetic contextual bandit with a known optimum, for tests and docs.

Each episode draws a state ``s ~ N(0, I)``; the (latent) action ``a`` earns
``r = -‖a - W s‖²`` for a fixed matrix ``W`` with entries ``N(0, scale²/state_dim)``, so the
optimal action ``W s`` has about unit variance per dimension, like the behaviour VAE's prior.
The optimum is ``r = 0``; the initial N(0, I) policy expects ``-(scale² + 1) · action_dim``.

It follows the :class:`dppt.algos.train.Episodes` protocol, like the simulated tasks.
"""

from __future__ import annotations

import numpy as np

from dppt.policy.gaussian_mlp import GaussianMLPPolicy


class LinearBandit:
    """One-step episodes with reward ``-‖a - W s‖²``."""

    def __init__(
        self, state_dim: int = 2, action_dim: int = 5, scale: float = 1.0, seed: int = 0
    ) -> None:
        if state_dim < 1 or action_dim < 1:
            raise ValueError(
                f"state_dim and action_dim must be >= 1, got {state_dim!r}, {action_dim!r}"
            )
        self.state_dim, self.action_dim = state_dim, action_dim
        rng = np.random.default_rng(seed)
        self.W = rng.normal(scale=scale / np.sqrt(state_dim), size=(action_dim, state_dim))
        self.states: np.ndarray | None = None

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        self.states = rng.standard_normal((n, self.state_dim))
        return self.states.copy()

    def step(self, actions: np.ndarray) -> np.ndarray:
        if self.states is None:
            raise ValueError("call reset(n, rng) before step(actions)")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (len(self.states), self.action_dim):
            raise ValueError(
                f"actions must have shape [{len(self.states)}, {self.action_dim}], "
                f"got {actions.shape}"
            )
        return self.reward(self.states, actions)

    def optimal_action(self, states: np.ndarray) -> np.ndarray:
        return np.asarray(states) @ self.W.T

    def reward(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return -np.sum((actions - self.optimal_action(states)) ** 2, axis=1)

    def expected_reward(self, policy: GaussianMLPPolicy, states: np.ndarray) -> float:
        """Exact mean reward of the *stochastic* policy on ``states``: ``-‖μ - Ws‖² - Σσ²``."""
        gap = policy.mean_action(states) - self.optimal_action(states)
        return float(-np.mean(np.sum(gap**2, axis=1)) - np.sum(policy.std() ** 2))
