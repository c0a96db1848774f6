"""Training the spatial autoencoder on in-memory tensors (paper Sec. III-A; docs/design.md §6,
*Training*, and §10).

:func:`train_spatial_autoencoder` minimises the mean squared error between the reconstruction
and the 60×60 clean grayscale target + ``smoothness_weight`` × :func:`smoothness_penalty` on
the feature points of consecutive frames of one sequence: by default the first difference
``||f_{t+1} - f_t||²`` (``"velocity"``, the paper's wording), or Finn et al.'s second difference
(``"acceleration"``). Frames belong to one sequence when they share a ``sequence_id`` at
consecutive indices; an epoch shuffles *windows* of ``window`` consecutive frames
(:func:`epoch_order`), so consecutive frames meet in a batch. A draw whose points miss the
object after its first epoch is restarted (:func:`missed_object_cm`). Settings:
:class:`PerceptionTrainConfig`; deterministic given its ``seed``.

Its speed figures for ``dppt bench``: :mod:`dppt.perception.speed`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from dppt.hardware import Hardware
from dppt.perception.readout import readout_error_cm
from dppt.perception.spatial_autoencoder import (
    SpatialAutoencoder,
    SpatialAutoencoderConfig,
    encode_images,
)
from dppt.seeding import RESTART_SEED_STRIDE

SMOOTHNESS_FORMS = ("velocity", "acceleration", "none")


@dataclass(frozen=True)
class PerceptionTrainConfig:
    """Optimisation settings for :func:`train_spatial_autoencoder`.

    ``smoothness_form``: ``"velocity"`` (first difference, default, the paper's "variability"),
    ``"acceleration"`` (Finn's second difference ``g_slow``) or ``"none"``. ``window``: how many
    consecutive frames of a sequence are kept together in a batch (≥ 3 for ``acceleration``).
    ``device``/``precision``: where and how to train (:class:`dppt.hardware.Hardware`), part of
    the config and so of the model's cache key. ``restart_above_cm``/``max_restarts``: when the
    object positions are given, a draw whose feature points missed the object after its first
    epoch is restarted from a fresh initialisation (:func:`missed_object_cm`; None: never).
    """

    model: SpatialAutoencoderConfig = field(default_factory=SpatialAutoencoderConfig)
    epochs: int = 20
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    smoothness_weight: float = 0.01
    smoothness_form: str = "velocity"
    window: int = 4
    seed: int = 0
    device: str = "cpu"  #: resolved (``cpu``/``cuda``): :func:`dppt.hardware.resolve`
    precision: str = "float32"  #: resolved (``float32``/``bf16``)
    restart_above_cm: float | None = 10.0  #: the missed-object check (:func:`missed_object_cm`)
    max_restarts: int = 3

    def __post_init__(self) -> None:
        Hardware(self.device, self.precision)  # validates
        if self.restart_above_cm is not None and not self.restart_above_cm > 0:
            raise ValueError(f"restart_above_cm must be > 0 or None, got {self.restart_above_cm}")
        if self.max_restarts < 0:
            raise ValueError(f"max_restarts must be >= 0, got {self.max_restarts}")
        if self.smoothness_form not in SMOOTHNESS_FORMS:
            raise ValueError(f"smoothness_form must be one of {SMOOTHNESS_FORMS}, "
                             f"got {self.smoothness_form!r}")
        for name in ("epochs", "batch_size", "window"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 (batch norm), got {self.batch_size}")
        if self.smoothness_form == "acceleration" and self.window < 3:
            raise ValueError(f"window must be >= 3 for smoothness_form='acceleration', "
                             f"got {self.window}")
        if self.lr <= 0 or self.smoothness_weight < 0 or self.weight_decay < 0:
            raise ValueError(f"need lr > 0, smoothness_weight >= 0, weight_decay >= 0; got "
                             f"{self.lr}, {self.smoothness_weight}, {self.weight_decay}")


def _check_data(inputs: Tensor, targets: Tensor, sequence_ids: np.ndarray,
                model: SpatialAutoencoderConfig) -> None:
    c, n, r = model.in_channels, model.image_size, model.recon_size
    if inputs.dim() != 4 or tuple(inputs.shape[1:]) != (c, n, n) or inputs.dtype != torch.float32:
        raise ValueError(f"inputs must be float32 [N, {c}, {n}, {n}], got {inputs.dtype} "
                         f"{tuple(inputs.shape)}")
    if tuple(targets.shape) != (len(inputs), r, r) or targets.dtype != torch.float32:
        raise ValueError(f"targets must be float32 [{len(inputs)}, {r}, {r}], got "
                         f"{targets.dtype} {tuple(targets.shape)}")
    if np.shape(sequence_ids) != (len(inputs),):
        raise ValueError(f"sequence_ids must have shape ({len(inputs)},), "
                         f"got {np.shape(sequence_ids)}")


def _runs(sequence_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: index of its sequence run and its position within the run."""
    ids = np.asarray(sequence_ids)
    new_run = np.ones(len(ids), dtype=bool)
    new_run[1:] = ids[1:] != ids[:-1]
    run = np.cumsum(new_run) - 1
    starts = np.flatnonzero(new_run)
    return run, np.arange(len(ids)) - starts[run]


def epoch_order(sequence_ids: np.ndarray, window: int, rng: np.random.Generator) -> np.ndarray:
    """A shuffled frame order in which windows of consecutive same-sequence frames stay together.

    Window borders are shifted by a random offset each epoch, so every consecutive pair is
    adjacent in some epoch.
    """
    run, pos = _runs(sequence_ids)
    chunk = (pos + rng.integers(window)) // window
    _, group = np.unique(np.stack([run, chunk], axis=1), axis=0, return_inverse=True)
    group = group.reshape(-1)
    rank = rng.permutation(group.max() + 1)
    return np.argsort(rank[group], kind="stable")


def _smoothness_masks(order: np.ndarray, sequence_ids: np.ndarray) -> np.ndarray:
    """``ok[j]``: frame ``order[j + 1]`` directly follows ``order[j]`` in the same sequence."""
    ids = np.asarray(sequence_ids)
    nxt, cur = order[1:], order[:-1]
    return (nxt == cur + 1) & (ids[nxt] == ids[cur])


def smoothness_penalty(features: Tensor, pair_ok: Tensor, form: str) -> Tensor:
    """Mean squared first (``velocity``) or second (``acceleration``) difference of features.

    ``pair_ok[j]`` (bool, ``[B - 1]``) says rows ``j`` and ``j + 1`` are consecutive frames; the
    mean is over valid pairs (or triplets) and is 0 when there are none. Summed over the 16
    coordinates.
    """
    if form == "none":
        return features.new_zeros(())
    diff = features[1:] - features[:-1]
    ok = pair_ok
    if form == "acceleration":
        diff = diff[1:] - diff[:-1]
        ok = pair_ok[1:] & pair_ok[:-1]
    w = ok.to(features.dtype)
    return (diff.square().sum(dim=1) * w).sum() / w.sum().clamp(min=1.0)


def _seeded_model(config: SpatialAutoencoderConfig, seed: int) -> SpatialAutoencoder:
    with torch.random.fork_rng(devices=[]):  # seed the init without touching the global RNG
        torch.manual_seed(seed)
        return SpatialAutoencoder(config)


def _optimizer(model: SpatialAutoencoder, lr: float, weight_decay: float) -> torch.optim.Adam:
    # Fused Adam: the 7.2 M-weight 2000→3600 decoder layer makes the foreach version cost ~30 ms
    # per step on this CPU, the fused one ~6 ms.
    return torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay, fused=True)


CHECK_IMAGES = 512  #: training images the missed-object check encodes


def missed_object_cm(model: SpatialAutoencoder, images: Tensor, positions: np.ndarray,
                     sequence_ids: np.ndarray) -> float:
    """Whether the feature points found the object, from training images only: the median
    error (cm) of a linear read-out fitted on the ``images`` (``[N, 3, 200, 200]``) of even
    sequences and scored on those of odd ones, against the object ``positions`` (``[N, 2]``, m).

    A draw that never finds the object scores an order of magnitude above one that does;
    :func:`train_spatial_autoencoder` restarts a draw above ``config.restart_above_cm``
    (docs/design.md §6, *Training*).
    """
    features = encode_images(model, images).numpy()
    fit = np.asarray(sequence_ids) % 2 == 0
    errors = readout_error_cm(features[fit], positions[fit], features[~fit], positions[~fit])
    return float(np.median(errors))


def train_spatial_autoencoder(inputs: Tensor, targets: Tensor, sequence_ids: np.ndarray,
                              config: PerceptionTrainConfig | None = None,
                              progress: bool = True,
                              on_epoch: Callable[[int, SpatialAutoencoder], dict[str, float]]
                              | None = None,
                              positions: np.ndarray | None = None
                              ) -> tuple[SpatialAutoencoder, dict[str, Any]]:
    """Train a spatial autoencoder; deterministic given ``config.seed``.

    Args:
        inputs: float32 ``[N, 3, 200, 200]`` mean-centred RGB (the composites).
        targets: float32 ``[N, 60, 60]`` clean grayscale images in [0, 1].
        sequence_ids: ``[N]``; equal ids at consecutive indices are consecutive frames.
        config: optimisation settings, including the model config.
        progress: show a tqdm bar over all steps.
        on_epoch: called after each epoch with ``(epoch, model)`` (model in eval mode, put back
            in train mode afterwards); the values it returns are appended to ``history[name]``
            (the convergence curves of held-out error against epoch). Its time is not counted
            in ``seconds``.
        positions: ``[N, 2]`` object positions (m). With them (and at least 512 images, so
            that half of them fit a read-out), a draw that missed the object after its first
            epoch (:func:`missed_object_cm` above ``config.restart_above_cm``) is restarted
            from seed ``config.seed + RESTART_SEED_STRIDE·k``, at most ``config.max_restarts``
            times; a draw that passes trains on exactly as without the check.

    Returns:
        The model in eval mode and a history dict with per-epoch ``loss``, ``recon_loss`` and
        ``smoothness`` (means over the epoch's batches), final ``temperature``, ``seconds``
        (all draws), ``images_per_second``, ``steps``, ``restarts`` and ``missed_object_cm``
        (the check of each draw, empty without positions).

    Under ``precision="bf16"`` the forward pass runs in bf16 autocast (float32 master weights;
    the last conv layer, soft-argmax, decoder and loss in float32) on channels-last batches,
    stored as the first layer's space-to-depth blocks (docs/design.md §6). Denormals are
    flushed to zero process-wide by ``import dppt`` (docs/design.md §6).
    """
    config = config or PerceptionTrainConfig()
    _check_data(inputs, targets, sequence_ids, config.model)
    inputs, targets = inputs.contiguous(), targets.contiguous()
    sequence_ids = np.asarray(sequence_ids)
    n, bs = len(inputs), config.batch_size
    if n < 2:
        raise ValueError(f"need at least 2 training images, got {n}")
    check_set = None  # (images, positions, sequence ids) of the missed-object check
    if positions is not None and config.restart_above_cm is not None and n >= CHECK_IMAGES:
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (n, 2):
            raise ValueError(f"positions must be [{n}, 2] (m), got shape {positions.shape}")
        pick = np.sort(np.random.default_rng(config.seed).permutation(n)[:CHECK_IMAGES])
        check_set = (inputs[pick].clone(), positions[pick], sequence_ids[pick])
    hw = Hardware(config.device, config.precision)
    batches = [(i, min(i + bs, n)) for i in range(0, n, bs)]
    if len(batches) > 1 and batches[-1][1] - batches[-1][0] < 2:  # a 1-image batch breaks BN
        batches = batches[:-1]
    # bf16 on the CPU: the images are stored once as NHWC bf16 (what autocast would cast every
    # batch to), in the first layer's space-to-depth form where it has one; a gathered batch is
    # then a channels-last view, no per-batch conversion
    model = hw.module(_seeded_model(config.model, config.seed)).train()
    blocked = hw.channels_last and model.conv[0].block is not None
    if hw.channels_last:
        inputs = _stored_bf16(model, inputs, blocked)
    x_buf = inputs.new_empty((bs, *inputs.shape[1:]))
    y_buf = targets.new_empty((bs, *targets.shape[1:]))
    checks: list[float] = []
    bar = tqdm(total=config.epochs * len(batches), desc="spatial autoencoder", unit="batch",
               disable=not progress)
    seconds = 0.0
    for restart in range(config.max_restarts + 1):
        seed = config.seed + RESTART_SEED_STRIDE * restart
        if restart:
            model = hw.module(_seeded_model(config.model, seed)).train()
        optimizer = _optimizer(model, config.lr, config.weight_decay)
        rng = np.random.default_rng(seed)
        history: dict[str, Any] = {"loss": [], "recon_loss": [], "smoothness": []}
        missed = False
        for epoch in range(1, config.epochs + 1):
            start = time.perf_counter()
            recon_mean, smooth_mean = _train_epoch(model, optimizer, inputs, targets,
                                                   sequence_ids, batches, (x_buf, y_buf),
                                                   blocked, hw, config, rng, bar)
            if epoch == 1 and check_set is not None:
                checks.append(missed_object_cm(model, *check_set))
                model.train()
                missed = checks[-1] > config.restart_above_cm and restart < config.max_restarts
            seconds += time.perf_counter() - start
            if missed:
                bar.write(f"spatial autoencoder: seed {seed} missed the object "
                          f"({checks[-1]:.1f} cm after one epoch); restarting")
                bar.reset()
                break
            history["recon_loss"].append(recon_mean)
            history["smoothness"].append(smooth_mean)
            history["loss"].append(recon_mean + config.smoothness_weight * smooth_mean)
            bar.set_postfix(recon=f"{recon_mean:.4g}", smooth=f"{smooth_mean:.3g}")
            if on_epoch is not None:
                for name, value in on_epoch(epoch, model.eval()).items():
                    history.setdefault(name, []).append(value)
                model.train()
        if not missed:
            break
    bar.close()
    steps = config.epochs * len(batches)
    history.update(temperature=float(model.temperature.detach()), seconds=seconds, steps=steps,
                   images_per_second=sum(b - a for a, b in batches) * config.epochs / seconds,
                   restarts=restart, missed_object_cm=checks)
    # back to the CPU and the default memory format: the same model whether trained here or
    # loaded from its checkpoint
    return model.to("cpu", memory_format=torch.contiguous_format).eval(), history


def _train_epoch(model: SpatialAutoencoder, optimizer: torch.optim.Optimizer, inputs: Tensor,
                 targets: Tensor, sequence_ids: np.ndarray, batches: list[tuple[int, int]],
                 buffers: tuple[Tensor, Tensor], blocked: bool, hw: Hardware,
                 config: PerceptionTrainConfig, rng: np.random.Generator, bar: Any
                 ) -> tuple[float, float]:
    """One epoch over shuffled windows (:func:`epoch_order`); returns the epoch's mean
    reconstruction loss and smoothness penalty. ``inputs`` are as stored (NHWC bf16 when
    ``hw.channels_last``); batches are gathered into ``buffers``."""
    x_buf, y_buf = buffers
    order = epoch_order(sequence_ids, config.window, rng)
    pair_ok = torch.from_numpy(_smoothness_masks(order, sequence_ids)).to(hw.device)
    order_t = torch.from_numpy(order)
    sums = torch.zeros(2, device=hw.device)
    for a, b in batches:
        idx = order_t[a:b]
        x = torch.index_select(inputs, 0, idx, out=x_buf[:b - a])
        x = x.permute(0, 3, 1, 2) if hw.channels_last else x.to(hw.device)
        y = torch.index_select(targets, 0, idx, out=y_buf[:b - a]).to(hw.device)
        with hw.autocast():
            features, recon = model(x, blocked)
        recon_loss = torch.nn.functional.mse_loss(recon.float(), y)
        smooth = smoothness_penalty(features.float(), pair_ok[a:b - 1], config.smoothness_form)
        loss = recon_loss + config.smoothness_weight * smooth
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        sums += torch.stack((recon_loss.detach(), smooth.detach()))
        bar.update()
    recon_mean, smooth_mean = (sums / len(batches)).tolist()
    return recon_mean, smooth_mean


def _stored_bf16(model: SpatialAutoencoder, inputs: Tensor, blocked: bool,
                 chunk: int = 256) -> Tensor:
    """``inputs`` as contiguous NHWC bf16, as space-to-depth blocks if ``blocked``; converted in
    chunks so that no second full-size copy is held."""
    def convert(x: Tensor) -> Tensor:
        x = x.to(torch.bfloat16)
        return (model.to_blocks(x) if blocked else x).permute(0, 2, 3, 1)

    out = torch.empty((len(inputs), *convert(inputs[:1]).shape[1:]), dtype=torch.bfloat16)
    for i in range(0, len(inputs), chunk):
        out[i:i + chunk] = convert(inputs[i:i + chunk])
    return out
