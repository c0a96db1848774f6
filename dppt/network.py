"""The deep predictive policy as one object: image -> 2 s of joint-velocity commands (paper Fig. 3).

``u_{t:t+T} = g_b(a_t)``, ``a_t ~ π'(s_t)``, ``s_t = f_p(o_t)``: the perception encoder ``f_p``
(spatial autoencoder, frozen), the policy super-layer ``π'`` (Gaussian MLP, the only part policy
search trains) and the behaviour decoder ``g_b`` (trajectory VAE, frozen; trained on ``sim``
data only). With ``deterministic=True`` the policy's mean action is used (the paper's
deterministic policy, Tables I and II).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from dppt.behavior.vae import TrajectoryVAE, decode
from dppt.perception.spatial_autoencoder import encode_images
from dppt.policy.gaussian_mlp import GaussianMLPPolicy
from dppt.sim.tasks.base import Outcome


def freeze(module: nn.Module) -> nn.Module:
    """Eval mode and no gradients: a pre-trained super-layer kept fixed (paper Sec. IV-C)."""
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


@torch.no_grad()
def perceive(perception: nn.Module, images: np.ndarray, batch_size: int = 64) -> np.ndarray:
    """``s = f_p(o)`` with a frozen encoder: mean-centred images ``[N, 200, 200, 3]`` (float32)
    -> feature points ``[N, 16]`` (float64, in [-1, 1])."""
    x = torch.as_tensor(np.asarray(images, dtype=np.float32)).permute(0, 3, 1, 2)
    return encode_images(perception, x, batch_size).double().numpy()


class DeepPredictivePolicy:
    """``f_p`` -> ``π'`` -> ``g_b``; ``perception`` may be None when the state is given directly
    (the reaching task's 2-D target)."""

    def __init__(self, perception: nn.Module | None, policy: GaussianMLPPolicy,
                 behavior: TrajectoryVAE) -> None:
        self.perception = freeze(perception) if perception is not None else None
        self.policy = policy
        self.behavior = freeze(behavior)

    def states(self, images: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """``s = f_p(o)``: mean-centred images ``[N, 200, 200, 3]`` -> features ``[N, 16]``."""
        if self.perception is None:
            raise ValueError("this network has no perception layer; pass states directly")
        return perceive(self.perception, images, batch_size)

    def actions(self, states: np.ndarray, deterministic: bool = False,
                rng: np.random.Generator | None = None) -> np.ndarray:
        """``a ~ π'(s)`` (or its mean)."""
        if deterministic:
            return self.policy.mean_action(states)
        return self.policy.sample(states, rng if rng is not None else np.random.default_rng())

    def trajectories(self, actions: np.ndarray) -> np.ndarray:
        """``u = g_b(a)``: latent actions ``[N, 5]`` -> ``[N, 20, 7]`` rad/s."""
        return decode(self.behavior, actions)

    def __call__(self, images: np.ndarray, deterministic: bool = False,
                 rng: np.random.Generator | None = None) -> np.ndarray:
        """Images -> trajectories, the whole network."""
        return self.trajectories(self.actions(self.states(images), deterministic, rng))


class Evaluable(Protocol):
    """An episode source that can be set to given scenes: what :func:`evaluate` needs."""

    def observe(self, scenes: Sequence[Any]) -> np.ndarray:
        """Set up one episode per scene; return their states."""
        ...

    def execute(self, actions: np.ndarray) -> Outcome:
        """Run the set-up episodes with latent actions; return the whole outcome."""
        ...


def evaluate(act: Callable[[np.ndarray], np.ndarray], episodes: Evaluable,
             scenes: Sequence[Any]) -> Outcome:
    """The deterministic policy ``act`` (e.g. ``μ(s)``) once on each scene (Tables I and II).

    The one evaluation every experiment uses: reaching on its fixed targets, the robot tasks
    through the full network on seeded scenes with each distractor condition, and the
    oracle-state diagnosis.
    """
    return episodes.execute(act(episodes.observe(scenes)))
