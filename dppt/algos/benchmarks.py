"""Benchmarks of the policy layer for ``dppt bench`` (speed as ratios to a bare baseline).

``trpo_update_ms`` times one TRPO update (the bar is ≤ 50 ms) on the paper's batch size:
25 one-step episodes, 16-D state (the perception features), 5-D latent action.
``policy_forward_backward_ms`` is the bare baseline of the same run: one forward and backward pass
of the same policy's log-likelihood on the same batch; TRPO costs about 10 conjugate-gradient
Hessian-vector products and up to 15 line-search forwards on top of it.

Both run single-threaded (``torch.set_num_threads(1)``, restored afterwards): for networks this
small, thread start-up costs more than it saves.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dppt.algos.trpo import TRPO
from dppt.policy.bandit import LinearBandit
from dppt.policy.gaussian_mlp import GaussianMLPPolicy
from dppt.threads import torch_threads

STATE_DIM, ACTION_DIM, N_EPISODES = 16, 5, 25


def _batch(seed: int) -> tuple[GaussianMLPPolicy, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    bandit = LinearBandit(STATE_DIM, ACTION_DIM, seed=seed)
    policy = GaussianMLPPolicy(STATE_DIM, ACTION_DIM, seed=seed)
    states = bandit.reset(N_EPISODES, rng)
    actions = policy.sample(states, rng)
    return policy, states, actions, bandit.step(actions)


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats!r}")
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def trpo_update_ms(repeats: int = 20, seed: int = 0) -> float:
    """Median wall milliseconds of one TRPO update (25 episodes, 16-D state, 5-D action)."""
    policy, states, actions, rewards = _batch(seed)
    theta0 = policy.get_flat()
    trpo = TRPO(policy)
    trpo.update(states, actions, rewards)  # fit the baseline once, as from iteration 1 on

    def update() -> None:
        policy.set_flat(theta0)  # every repeat does the same work
        trpo.update(states, actions, rewards)

    with torch_threads(1):
        return _median_ms(update, repeats)


def policy_forward_backward_ms(repeats: int = 20, seed: int = 0) -> float:
    """Median wall milliseconds of a bare forward + backward of the log-likelihood, same batch."""
    policy, states, actions, _ = _batch(seed)
    s, a = policy.as_tensor(states), policy.as_tensor(actions)

    def forward_backward() -> None:
        policy.zero_grad()
        policy.log_prob(s, a).mean().backward()

    with torch_threads(1):
        return _median_ms(forward_backward, repeats)
