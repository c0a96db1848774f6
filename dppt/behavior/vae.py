"""The trajectory VAE whose decoder is the behaviour super-layer ``g_b`` (paper Sec. II, III-B;
docs/design.md §5, *VAE*).

:class:`TrajectoryVAE`: a ``[B, 20, 7]`` joint-velocity trajectory (rad/s) is flattened to 140
values; encoder 140 → 1000 → 500 (shared) → two 250-unit branches for the mean and log-variance
of a 5-D latent; decoder 5 → 250 → 500 → 1000 → 140; ELU activations; prior N(0, I).
``g_b(a)`` is the decoder's mean output (:meth:`TrajectoryVAE.decode`; :func:`decode` on numpy).
Inputs are divided per joint by that joint's standard deviation over the training set (buffer
``scale``, saved in the checkpoint).

:func:`train_vae` minimises ½ × the sum of squared errors over the 140 scaled values +
``VAEConfig.kl_weight`` × KL, with Adam and cosine learning-rate decay on one torch thread,
deterministic given ``VAEConfig.seed``. ``device``/``precision`` (:mod:`dppt.hardware`): bf16
autocast of the matrix products where the device has native bf16, weights and losses in
float32; the trained model is returned on the CPU, in eval mode.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from tqdm.auto import trange

from dppt.hardware import Hardware
from dppt.seeding import VAE_NOISE_SEED_OFFSET
from dppt.sim import arm
from dppt.threads import torch_threads

N_IN = arm.T * arm.N_JOINTS  # 140


@dataclass(frozen=True)
class VAEConfig:
    """Architecture and training of the trajectory VAE (paper values as defaults)."""

    latent_dim: int = 5
    encoder_hidden: tuple[int, int] = (1000, 500)  #: shared layers
    branch_hidden: int = 250  #: each of the mean and log-variance branches
    #: weight of the KL term; 1.0 would be the unit-variance Gaussian likelihood VAE. 0.05 keeps
    #: the reconstruction error of executed trajectories under 2 cm while the prior stays valid.
    kl_weight: float = 0.05
    epochs: int = 80
    batch_size: int = 128
    lr: float = 1e-3
    lr_final: float = 1e-4  #: cosine decay target
    seed: int = 0
    device: str = "cpu"  #: resolved (``cpu``/``cuda``): :func:`dppt.hardware.resolve`
    precision: str = "float32"  #: resolved (``float32``/``bf16``): autocast of the products

    def __post_init__(self) -> None:
        Hardware(self.device, self.precision)  # validates


class TrajectoryVAE(nn.Module):
    """Encoder ``f_b(a|u)`` and decoder ``g_b(a)`` over 20x7 velocity trajectories."""

    def __init__(self, config: VAEConfig | None = None) -> None:
        super().__init__()
        c = self.config = config or VAEConfig()
        h1, h2 = c.encoder_hidden
        self.shared = nn.Sequential(nn.Linear(N_IN, h1), nn.ELU(), nn.Linear(h1, h2), nn.ELU())
        self.mean_head = nn.Sequential(nn.Linear(h2, c.branch_hidden), nn.ELU(),
                                       nn.Linear(c.branch_hidden, c.latent_dim))
        self.logvar_head = nn.Sequential(nn.Linear(h2, c.branch_hidden), nn.ELU(),
                                         nn.Linear(c.branch_hidden, c.latent_dim))
        self.decoder = nn.Sequential(
            nn.Linear(c.latent_dim, c.branch_hidden), nn.ELU(), nn.Linear(c.branch_hidden, h2),
            nn.ELU(), nn.Linear(h2, h1), nn.ELU(), nn.Linear(h1, N_IN))
        self.register_buffer("scale", torch.ones(arm.N_JOINTS))

    def _flat(self, u: torch.Tensor) -> torch.Tensor:
        return (u / self.scale).reshape(-1, N_IN)

    def encode(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-variance of ``f_b(a | u)`` for trajectories ``[B, 20, 7]`` (rad/s)."""
        h = self.shared(self._flat(u))
        return self.mean_head(h), self.logvar_head(h)

    def decode(self, a: torch.Tensor) -> torch.Tensor:
        """``g_b(a)``: latent actions ``[B, 5]`` -> mean trajectories ``[B, 20, 7]`` (rad/s)."""
        return self.decoder(a).reshape(-1, arm.T, arm.N_JOINTS) * self.scale

    def forward(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, logvar = self.encode(u)
        a = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        return self.decode(a), mu, logvar

    def loss(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(total, reconstruction, KL) per trajectory, averaged over the batch."""
        recon, mu, logvar = (t.float() for t in self(u))  # float32 losses under autocast
        rec = 0.5 * ((self._flat(recon) - self._flat(u)) ** 2).sum(1).mean()
        kl = kl_per_dim(mu, logvar).sum(1).mean()
        return rec + self.config.kl_weight * kl, rec, kl


def kl_per_dim(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, 1)) per latent dimension (paper Eq. 1)."""
    return 0.5 * (mu**2 + logvar.exp() - 1.0 - logvar)


def held_out_recon(model: TrajectoryVAE, u: np.ndarray) -> float:
    """Mean reconstruction loss (the training loss's term, scaled units) of the encoder means
    of trajectories ``u``: the convergence curve's y value (no sampling, so no RNG draw)."""
    with torch.no_grad():
        x = torch.as_tensor(np.asarray(u), dtype=torch.float32)
        mu, _ = model.encode(x)
        return float(0.5 * ((model._flat(model.decode(mu)) - model._flat(x)) ** 2).sum(1).mean())


def train_vae(trajectories: np.ndarray, config: VAEConfig | None = None,
              progress: bool = True, held_out: np.ndarray | None = None
              ) -> tuple[TrajectoryVAE, dict]:
    """Train a trajectory VAE on ``[N, 20, 7]`` trajectories; returns (model in eval, history).

    ``held_out``: trajectories whose :func:`held_out_recon` is recorded after every epoch
    (``history["held_out_recon"]``, the curve that fixes the epoch count, docs/design.md §5).
    """
    c = config or VAEConfig()
    u = torch.as_tensor(np.asarray(trajectories), dtype=torch.float32)
    if u.ndim != 3 or u.shape[1:] != (arm.T, arm.N_JOINTS) or len(u) < 2:
        raise ValueError(f"trajectories must have shape [N >= 2, {arm.T}, {arm.N_JOINTS}], "
                         f"got {tuple(u.shape)}")
    gen = torch.Generator().manual_seed(c.seed)
    hw = Hardware(c.device, c.precision)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(c.seed)
        model = TrajectoryVAE(c)
    model.scale.copy_(u.std(dim=(0, 1)).clamp_min(1e-3))
    model, u = model.to(hw.device), u.to(hw.device)
    opt = torch.optim.Adam(model.parameters(), lr=c.lr)
    steps_per_epoch = max(1, len(u) // c.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, c.epochs * steps_per_epoch,
                                                       eta_min=c.lr_final)
    history: dict[str, list] = {"loss": [], "recon": [], "kl": []}
    t0 = time.perf_counter()
    model.train()
    # one thread: deterministic, and no oversubscription on a busy 2-core machine
    with torch_threads(1), torch.random.fork_rng(devices=[]):
        torch.manual_seed(c.seed + VAE_NOISE_SEED_OFFSET)  # the reparameterisation noise
        for _ in trange(c.epochs, desc="trajectory VAE", disable=not progress, unit="epoch"):
            order = torch.randperm(len(u), generator=gen).to(hw.device)
            sums = torch.zeros(3, device=hw.device)
            for b in range(steps_per_epoch):
                batch = u[order[b * c.batch_size:(b + 1) * c.batch_size]]
                with hw.autocast():
                    loss, rec, kl = model.loss(batch)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sched.step()
                sums += torch.stack([loss.detach(), rec.detach(), kl.detach()])
            for key, v in zip(("loss", "recon", "kl"), (sums / steps_per_epoch).tolist(),
                              strict=True):
                history[key].append(v)
            if held_out is not None:
                history.setdefault("held_out_recon", []).append(
                    held_out_recon(model.eval(), held_out))
                model.train()
    history["train_seconds"] = time.perf_counter() - t0
    history["samples_per_second"] = c.epochs * steps_per_epoch * c.batch_size / max(
        history["train_seconds"], 1e-9)
    return model.cpu().eval(), history


@torch.no_grad()
def decode(model: TrajectoryVAE, a: np.ndarray) -> np.ndarray:
    """``g_b`` on numpy: latent actions ``[B, 5]`` -> trajectories ``[B, 20, 7]`` (float64)."""
    return model.decode(torch.as_tensor(np.asarray(a), dtype=torch.float32)).double().numpy()


@torch.no_grad()
def reconstruct(model: TrajectoryVAE, u: np.ndarray) -> np.ndarray:
    """Decode the encoder means of trajectories ``[B, 20, 7]``."""
    mu, _ = model.encode(torch.as_tensor(np.asarray(u), dtype=torch.float32))
    return model.decode(mu).double().numpy()
