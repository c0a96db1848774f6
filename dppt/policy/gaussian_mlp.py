"""Policy super-layer π'(s): a Gaussian MLP over the 5-D latent action (paper Sec. III-C).

``μ(s)`` is an MLP with tanh hidden layers (32, 32); the log-std is a learnable vector that does not
depend on the state (rllab's ``GaussianMLPPolicy`` defaults: ``learn_std=True``, ``init_std=1``,
``min_std=1e-6``, std parametrised as ``exp``). Hidden weights are Glorot-uniform with zero biases,
as in rllab; the **output layer is zero-initialised**, so the initial policy is exactly N(0, I) for
every input state, as the paper requires (Algorithm 1, first line).

The network runs in float64 by default: it is tiny, and float64 makes TRPO's Hessian-vector
products and the finite-difference checks in the tests meaningful.

The flat parameter vector (``get_flat``/``set_flat``, used by CEM, REPS' L-BFGS and TRPO's line
search) lists ``torch.nn.Module.parameters()`` in order: ``log_std`` first, then the MLP's
weights and biases layer by layer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Independent, Normal


class GaussianMLPPolicy(nn.Module):
    """State → N(μ(s), diag σ²) over the latent action.

    Args:
        state_dim: size of the input state (2 for the reaching target, 16 for feature points).
        action_dim: size of the latent action (the behaviour VAE's latent, 5).
        hidden: hidden layer widths (tanh).
        init_std: initial standard deviation of every action dimension.
        min_std: lower bound on σ (rllab's ``min_std``), applied to ``log_std`` when used.
        seed: if given, the hidden-layer initialisation uses this seed (independent of torch's
            global RNG), so two policies built with the same seed are identical.
        dtype: torch dtype of the parameters.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int = 5,
        hidden: Sequence[int] = (32, 32),
        init_std: float = 1.0,
        min_std: float = 1e-6,
        seed: int | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        for name, value in (("state_dim", state_dim), ("action_dim", action_dim)):
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not all(isinstance(h, int | np.integer) and h > 0 for h in hidden):
            raise ValueError(f"hidden must be positive integers, got {hidden!r}")
        if not (init_std > 0 and min_std > 0):
            raise ValueError(f"init_std and min_std must be > 0, got {init_std!r}, {min_std!r}")
        self.state_dim, self.action_dim = int(state_dim), int(action_dim)
        self.hidden, self.min_std = tuple(int(h) for h in hidden), float(min_std)

        sizes = (self.state_dim, *self.hidden)
        layers: list[nn.Module] = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(n_in, n_out, dtype=dtype), nn.Tanh()]
        layers.append(nn.Linear(sizes[-1], self.action_dim, dtype=dtype))
        self.mean_net = nn.Sequential(*layers)
        self.log_std = nn.Parameter(torch.full((self.action_dim,), math.log(init_std), dtype=dtype))

        generator = None if seed is None else torch.Generator().manual_seed(int(seed))
        with torch.no_grad():
            for layer in self.mean_net[:-1]:
                if isinstance(layer, nn.Linear):
                    bound = math.sqrt(6.0 / (layer.in_features + layer.out_features))
                    layer.weight.uniform_(-bound, bound, generator=generator)
                    layer.bias.zero_()
            self.mean_net[-1].weight.zero_()  # paper: output N(0, I) for every input
            self.mean_net[-1].bias.zero_()

    @property
    def dtype(self) -> torch.dtype:
        return self.log_std.dtype

    @property
    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def as_tensor(self, x: np.ndarray | Tensor) -> Tensor:
        """A batch as a tensor of the policy's dtype."""
        return torch.as_tensor(x, dtype=self.dtype)

    def forward(self, states: Tensor) -> tuple[Tensor, Tensor]:
        """Mean ``[n, action_dim]`` and log-std (broadcast to ``[n, action_dim]``)."""
        mean = self.mean_net(states)
        log_std = torch.clamp(self.log_std, min=math.log(self.min_std))
        return mean, log_std.expand_as(mean)

    def distribution(self, states: Tensor) -> Normal:
        """Per-dimension ``Normal`` (sum ``log_prob`` over the last axis for the joint density)."""
        mean, log_std = self(states)
        # no argument validation: non-finite parameters must give NaN, not raise (see algos/base)
        return Normal(mean, log_std.exp(), validate_args=False)

    def log_prob(self, states: Tensor, actions: Tensor) -> Tensor:
        """Joint log-density of ``actions`` under π'(·|s), shape ``[n]``."""
        return Independent(self.distribution(states), 1, validate_args=False).log_prob(actions)

    def std(self) -> np.ndarray:
        """Current σ per action dimension (state independent)."""
        with torch.no_grad():
            return torch.clamp(self.log_std, min=math.log(self.min_std)).exp().numpy().copy()

    def _states(self, states: np.ndarray) -> tuple[Tensor, bool]:
        x = np.asarray(states, dtype=float)
        single = x.ndim == 1
        x = x[None] if single else x
        if x.ndim != 2 or x.shape[1] != self.state_dim:
            raise ValueError(
                f"states must have shape [n, {self.state_dim}] (or [{self.state_dim}]), "
                f"got {np.shape(states)}"
            )
        return self.as_tensor(x), single

    def mean_action(self, states: np.ndarray) -> np.ndarray:
        """The deterministic policy μ(s) (paper Tables I and II), as numpy."""
        s, single = self._states(states)
        with torch.no_grad():
            mean = self.mean_net(s).numpy().astype(np.float64)
        return mean[0] if single else mean

    def sample(self, states: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Stochastic actions a ~ π'(·|s), drawn with ``rng`` (like rllab: μ + σ·ε)."""
        s, single = self._states(states)
        with torch.no_grad():
            mean, log_std = self(s)
        noise = rng.standard_normal(mean.shape)
        actions = mean.numpy() + np.exp(log_std.numpy()) * noise
        return actions[0] if single else actions

    def get_flat(self) -> np.ndarray:
        """All parameters as one float64 vector (a copy)."""
        return nn.utils.parameters_to_vector(self.parameters()).detach().numpy().astype(np.float64)

    def set_flat(self, flat: np.ndarray | Tensor) -> None:
        """Load all parameters from one vector of length ``n_params``."""
        flat = torch.as_tensor(flat, dtype=self.dtype).reshape(-1)
        if flat.numel() != self.n_params:
            raise ValueError(f"flat must have {self.n_params} values, got {flat.numel()}")
        with torch.no_grad():
            nn.utils.vector_to_parameters(flat.clone(), self.parameters())
