"""The linear behaviour baseline: principal components of the trajectory dataset as ``g_b``
(docs/behavior-study.md, *The family*).

:func:`fit_linear` takes the training trajectories ``[N, 20, 7]`` (rad/s), divides each joint by
its standard deviation over the set (as the VAE does, :mod:`dppt.behavior.vae`), and keeps the
``latent_dim`` leading principal components of the 140 scaled values. A latent coordinate is
the projection on one component divided by that component's standard deviation, so the codes
of the dataset have zero mean and unit variance, like a VAE prior: ``g_b(a) = (m + (a * σ) V)
* scale``. It is the simplest generative model with a linear decoder, and its decoder is
deterministic given the dataset (no seed, no training).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from dppt.behavior.vae import VAEConfig
from dppt.sim import arm

N_IN = arm.T * arm.N_JOINTS  # 140


class LinearTrajectoryModel(nn.Module):
    """PCA encoder and decoder over 20x7 velocity trajectories, with :class:`TrajectoryVAE`'s
    interface (``encode``, ``decode``, ``scale``, ``config.latent_dim``).

    Buffers: ``scale [7]`` (per-joint std), ``mean [140]`` (scaled), ``components [d, 140]``
    (orthonormal rows), ``std [d]`` (the codes' standard deviations before unit scaling).
    """

    def __init__(self, config: VAEConfig) -> None:
        super().__init__()
        self.config = config
        d = config.latent_dim
        self.register_buffer("scale", torch.ones(arm.N_JOINTS))
        self.register_buffer("mean", torch.zeros(N_IN))
        self.register_buffer("components", torch.zeros(d, N_IN))
        self.register_buffer("std", torch.ones(d))

    def encode(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Unit-variance codes ``[B, d]`` of trajectories ``[B, 20, 7]``, and a log-variance of
        zeros (a PCA code has no posterior; the value is a placeholder of the VAE's interface)."""
        x = (u / self.scale).reshape(-1, N_IN) - self.mean
        a = (x @ self.components.T) / self.std
        return a, torch.zeros_like(a)

    def decode(self, a: torch.Tensor) -> torch.Tensor:
        """``g_b(a)``: codes ``[B, d]`` -> trajectories ``[B, 20, 7]`` (rad/s), linear in ``a``."""
        x = self.mean + (a * self.std) @ self.components
        return x.reshape(-1, arm.T, arm.N_JOINTS) * self.scale


def fit_linear(trajectories: np.ndarray, config: VAEConfig) -> LinearTrajectoryModel:
    """The PCA model of ``config.latent_dim`` components of trajectories ``[N, 20, 7]``
    (float64 SVD, stored as float32), frozen and in eval mode."""
    u = np.asarray(trajectories, dtype=np.float64)
    d = config.latent_dim
    if u.ndim != 3 or u.shape[1:] != (arm.T, arm.N_JOINTS) or not 1 <= d <= min(len(u) - 1, N_IN):
        raise ValueError(f"trajectories must have shape [N > latent_dim, {arm.T}, "
                         f"{arm.N_JOINTS}] with 1 <= latent_dim <= {N_IN}, got "
                         f"{u.shape} and latent_dim={d}")
    scale = np.maximum(u.std(axis=(0, 1), ddof=1), 1e-3)  # as the VAE's (unbiased)
    x = (u / scale).reshape(len(u), N_IN)
    mean = x.mean(axis=0)
    _, singular, vt = np.linalg.svd(x - mean, full_matrices=False)
    model = LinearTrajectoryModel(config)
    for name, value in (("scale", scale), ("mean", mean), ("components", vt[:d]),
                        ("std", singular[:d] / np.sqrt(len(u) - 1))):
        getattr(model, name).copy_(torch.as_tensor(value, dtype=torch.float32))
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model


__all__ = ["LinearTrajectoryModel", "fit_linear"]
