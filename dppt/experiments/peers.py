"""Peer implementation for the reaching experiment: sb3-contrib's TRPO (docs/design.md §8).

Needs the optional ``peers`` extra (sb3-contrib, stable-baselines3, gymnasium), imported at the
top, so import this module lazily (as :func:`dppt.experiments.reaching.run_trial` does, after
:func:`~dppt.experiments.reaching.peers_missing`).

:class:`OneStepReachEnv` is a gymnasium one-step environment with the trial's task, state
(the normalised 2-D target), reward, behaviour decoder and targets: the action is the 5-D latent
(``Box(-10, 10)``, far outside the N(0, I) prior, so sb3's clipping does not bind), executed
through ``g_b`` in ``sim``. :func:`train_sb3_trpo` trains with ``n_steps = batch_size = 25`` and
``total_timesteps = 15 x 25``, the training targets in consecutive random permutations;
everything else is sb3-contrib's default ((64, 64) tanh MLP, orthogonal init, log-std 0, a
learned value function with 10 Adam steps of lr 1e-3 per update, GAE(0.99, 0.95), normalised
advantages, target KL 0.01, 15 CG steps, damping 0.1, 10 line-search steps × 0.8). Episodes
run one at a time (a gymnasium environment steps one episode).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from sb3_contrib import TRPO
from stable_baselines3.common.logger import Logger

ACTION_BOUND = 10.0


class OneStepReachEnv(gym.Env):
    """Reaching as a one-step gymnasium env over the fixed targets of ``episodes``."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, episodes: Any, action_dim: int = 5, seed: int = 0) -> None:
        super().__init__()
        self.episodes = episodes
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (episodes.state_dim,), np.float32)
        self.action_space = gym.spaces.Box(-ACTION_BOUND, ACTION_BOUND, (action_dim,),
                                           np.float32)
        self._order_rng = np.random.default_rng(seed)
        self._queue: list[int] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if not self._queue:  # the next permutation of the training targets
            self._queue = list(self.episodes.order(len(self.episodes.targets), self._order_rng))
        state = self.episodes.select(np.array([self._queue.pop(0)]))
        return state[0].astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = float(self.episodes.step(np.asarray(action, dtype=np.float64)[None])[0])
        obs = np.zeros(self.observation_space.shape, np.float32)
        return obs, reward, True, False, {}


def train_sb3_trpo(episodes: Any, n_iterations: int, n_episodes: int, seed: int
                   ) -> Callable[[np.ndarray], np.ndarray]:
    """Train sb3-contrib's TRPO on ``episodes`` for ``n_iterations x n_episodes`` episodes.

    Returns the deterministic policy (the Gaussian's mean) as ``states [n, 2] -> actions``.
    """
    env = OneStepReachEnv(episodes, seed=seed)
    model = TRPO("MlpPolicy", env, n_steps=n_episodes, batch_size=n_episodes, seed=seed,
                 device="cpu", verbose=0)
    # A logger with no outputs: sb3's default one creates an empty /tmp/SB3-<date> folder per run.
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=n_iterations * n_episodes)

    def act(states: np.ndarray) -> np.ndarray:
        actions, _ = model.predict(np.asarray(states, dtype=np.float32), deterministic=True)
        return np.asarray(actions, dtype=np.float64)

    return act
