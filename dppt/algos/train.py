"""Algorithm 1 of the paper (Sec. III-C): train the policy super-layer by policy search.

An episode source is anything with the batched, gym-like :class:`Episodes` protocol: ``reset``
sets up ``n`` episodes and returns their states (``s = f_p(o)`` for the robot tasks, the 2-D
target for reaching, a random context for :class:`~dppt.policy.bandit.LinearBandit`); ``step``
runs them with latent actions (``u = g_b(a)`` on the robot) and returns one terminal reward each.

Reproducibility (design.md §10): ``seed`` seeds torch and the numpy ``Generator`` that draws every
state, action and CEM parameter sample. The policy's hidden-layer initialisation happens when
the policy is built: pass ``algorithm`` by name (the policy is then built from ``seed``) or build
the policy with ``GaussianMLPPolicy(..., seed=...)`` for bit-identical records.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
import pandas as pd
import torch
from tqdm.auto import trange

from dppt.algos.base import Algorithm
from dppt.algos.registry import make_algorithm
from dppt.policy.gaussian_mlp import GaussianMLPPolicy


class Episodes(Protocol):
    """A batched source of one-step episodes (see module docstring)."""

    state_dim: int

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Set up ``n`` episodes; return their states ``[n, state_dim]``."""
        ...

    def step(self, actions: np.ndarray) -> np.ndarray:
        """Run them with latent actions ``[n, action_dim]``; return rewards ``[n]``."""
        ...


def train_policy(
    episodes: Episodes,
    algorithm: Algorithm | str,
    n_iterations: int = 15,
    n_episodes: int = 25,
    seed: int = 0,
    progress: bool = False,
    callback: Callable[[int, GaussianMLPPolicy], None] | None = None,
) -> tuple[pd.DataFrame, GaussianMLPPolicy]:
    """Run Algorithm 1; return one record per iteration and the trained policy.

    Args:
        episodes: the episode source (``Episodes`` protocol).
        algorithm: an :class:`~dppt.algos.Algorithm`, or a name for ``make_algorithm`` with its
            (faithful) defaults on a new ``GaussianMLPPolicy(episodes.state_dim, seed=seed)``.
        n_iterations, n_episodes: the paper's 15 iterations of 25 episodes.
        seed: fixes every random draw (see module docstring).
        progress: show a tqdm bar.
        callback: called as ``callback(iterations_done, policy)`` after every update, e.g. to
            evaluate the policy at intermediate budgets; it must not draw from ``seed``'s
            streams (evaluating μ(s) on scenes of their own does not), so the run is unchanged.

    Returns:
        A frame with ``iteration``, ``mean_reward``, ``std_reward`` (of the stochastic episodes)
        and the algorithm's diagnostics per iteration, and ``algorithm.policy`` (its
        ``mean_action`` is the deterministic policy).
    """
    for name, value in (("n_iterations", n_iterations), ("n_episodes", n_episodes)):
        if not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    if isinstance(algorithm, str):
        algorithm = make_algorithm(algorithm, GaussianMLPPolicy(episodes.state_dim, seed=seed))

    records = []
    for iteration in trange(n_iterations, disable=not progress, desc=algorithm.name):
        states = episodes.reset(n_episodes, rng)  # s_t = f_p(o_t) for each episode
        actions = algorithm.act(states, rng)  # a_t ~ π'(s_t)
        rewards = np.asarray(episodes.step(actions), dtype=np.float64)  # run g_b(a_t), reward
        info = algorithm.update(states, actions, rewards)  # train π' on the triples
        stats = {"iteration": iteration, "mean_reward": rewards.mean(), "std_reward": rewards.std()}
        records.append({**stats, **info})
        if callback is not None:
            callback(iteration + 1, algorithm.policy)
    return pd.DataFrame.from_records(records), algorithm.policy


def evaluate_policy(
    episodes: Episodes,
    policy: GaussianMLPPolicy,
    n_episodes: int = 25,
    seed: int = 0,
    deterministic: bool = True,
) -> np.ndarray:
    """Rewards of ``n_episodes`` new episodes under μ(s) (sampled actions if not deterministic)."""
    rng = np.random.default_rng(seed)
    states = episodes.reset(n_episodes, rng)
    actions = policy.mean_action(states) if deterministic else policy.sample(states, rng)
    return np.asarray(episodes.step(actions), dtype=np.float64)
