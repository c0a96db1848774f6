"""The interface every policy-search algorithm shares, and their helpers (docs/design.md §7).

One iteration of Algorithm 1 (paper Sec. III-C) is::

    actions = algo.act(states, rng)              # propose the iteration's episodes
    rewards = <run the episodes>                 # one terminal reward each
    info = algo.update(states, actions, rewards) # train π' on the recorded triples

``update`` validates the batch (``ValueError`` for mismatched lengths, wrong widths, non-finite
values), runs the algorithm's ``_update``, and if that produced non-finite parameters restores
the previous ones and any algorithm state (``_checkpoint``/``_rollback``), warns and reports
``restored=True``. Every update reports ``kl`` (mean KL(old‖new) over the batch states) and
``policy_std`` (mean σ). Helpers: ``check_batch``, ``centered_advantages`` (rllab's z-scored
advantages), ``gaussian_kl`` / ``gaussian_log_prob`` (diagonal Gaussians, rllab's formulas),
``single_threaded_scipy_blas``.
"""

from __future__ import annotations

import ctypes
import functools
import math
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import scipy
import torch
from torch import Tensor

from dppt.policy.gaussian_mlp import GaussianMLPPolicy


def check_batch(
    states: np.ndarray, actions: np.ndarray, rewards: np.ndarray, policy: GaussianMLPPolicy
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch as float64 ``[n, state_dim]``, ``[n, action_dim]``, ``[n]``, or ValueError."""
    s = np.asarray(states, dtype=np.float64)
    a = np.asarray(actions, dtype=np.float64)
    r = np.asarray(rewards, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != policy.state_dim:
        raise ValueError(f"states must have shape [n, {policy.state_dim}], got {s.shape}")
    n = len(s)
    if n < 1:
        raise ValueError("states must hold at least one episode, got 0")
    if a.shape != (n, policy.action_dim):
        raise ValueError(
            f"actions must have shape [{n}, {policy.action_dim}] to match states, got {a.shape}"
        )
    if r.shape != (n,):
        raise ValueError(f"rewards must have shape [{n}] to match states, got {r.shape}")
    for name, x in (("states", s), ("actions", a), ("rewards", r)):
        bad = ~np.isfinite(x)
        if bad.any():
            rows = np.flatnonzero(bad.reshape(n, -1).any(axis=1))
            raise ValueError(
                f"{name} must be finite, got NaN/inf in episode(s) {rows[:10].tolist()}"
            )
    return s, a, r


def centered_advantages(rewards: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """rllab's ``center_adv``: z-score of ``r - b(s)`` over the batch (+1e-8 in the denominator).

    With one-step episodes the return is the reward, so ``r - b(s)`` is the advantage (GAE with
    λ = 1 over a single step).
    """
    adv = np.asarray(rewards, dtype=np.float64) - np.asarray(baseline, dtype=np.float64)
    return (adv - adv.mean()) / (adv.std() + 1e-8)


def gaussian_kl(
    old_mean: Tensor, old_log_std: Tensor, new_mean: Tensor, new_log_std: Tensor
) -> Tensor:
    """KL(old‖new) of diagonal Gaussians per row, as rllab's ``DiagonalGaussian.kl_sym``."""
    old_var, new_var = torch.exp(2 * old_log_std), torch.exp(2 * new_log_std)
    num = (old_mean - new_mean) ** 2 + old_var - new_var
    return torch.sum(num / (2 * new_var + 1e-8) + new_log_std - old_log_std, dim=-1)


def gaussian_log_prob(mean: Tensor, log_std: Tensor, actions: Tensor) -> Tensor:
    """Joint log-density of ``actions`` under diagonal Gaussians, per row."""
    z = (actions - mean) * torch.exp(-log_std)
    return -0.5 * torch.sum(z**2 + 2 * log_std + math.log(2 * math.pi), dim=-1)


@functools.cache
def _scipy_openblas() -> ctypes.CDLL | None:
    libs = Path(scipy.__file__).resolve().parent.parent / "scipy.libs"
    for path in sorted(libs.glob("libscipy_openblas*.so*")):
        try:
            lib = ctypes.CDLL(str(path))  # the copy scipy already loaded
            lib.scipy_openblas_get_num_threads.restype = ctypes.c_int
            lib.scipy_openblas_set_num_threads.argtypes = [ctypes.c_int]
            return lib
        except (OSError, AttributeError):
            continue
    return None


@contextmanager
def single_threaded_scipy_blas() -> Iterator[None]:
    """Run scipy's bundled OpenBLAS on one thread inside the block (a no-op if not found).

    For scipy's L-BFGS-B in REPS: results then do not depend on the thread count, and its many tiny
    BLAS calls do not wait for OpenBLAS's worker threads (docs/decisions.md, *REPS*).
    """
    lib = _scipy_openblas()
    if lib is None:
        yield
        return
    threads = lib.scipy_openblas_get_num_threads()
    lib.scipy_openblas_set_num_threads(1)
    try:
        yield
    finally:
        lib.scipy_openblas_set_num_threads(threads)


class Algorithm:
    """Base class: ``act`` proposes an iteration's actions, ``update`` learns from its batch."""

    name: str = "algorithm"

    def __init__(self, policy: GaussianMLPPolicy) -> None:
        if not isinstance(policy, GaussianMLPPolicy):
            raise ValueError(f"policy must be a GaussianMLPPolicy, got {type(policy).__name__}")
        self.policy = policy

    def act(self, states: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Stochastic latent actions ``[n, action_dim]`` for this iteration's episodes."""
        return self.policy.sample(states, rng)

    def update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        """One policy update from the batch; returns the diagnostics."""
        s, a, r = check_batch(states, actions, rewards, self.policy)
        checkpoint = self._checkpoint()
        x = self.policy.as_tensor(s)
        with torch.no_grad():
            old_mean, old_log_std = self.policy(x)
        info = self._update(s, a, r)
        restored = not np.all(np.isfinite(self.policy.get_flat()))
        if restored:
            self._rollback(checkpoint)
            warnings.warn(
                f"{self.name}: the update produced non-finite parameters; "
                "restored the previous ones",
                RuntimeWarning,
                stacklevel=2,
            )
        with torch.no_grad():
            kl = gaussian_kl(old_mean, old_log_std, *self.policy(x)).mean().item()
        policy_std = float(self.policy.std().mean())
        return {**info, "kl": kl, "policy_std": policy_std, "restored": restored}

    def _update(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
        raise NotImplementedError

    def _checkpoint(self) -> dict[str, Any]:
        """What ``_rollback`` needs to undo a failed update (extend for algorithm state)."""
        return {"policy": self.policy.get_flat()}

    def _rollback(self, checkpoint: dict[str, Any]) -> None:
        self.policy.set_flat(checkpoint["policy"])
