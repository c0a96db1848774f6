"""Speed figures of the spatial autoencoder's training for ``dppt bench`` (docs/design.md §10):
:func:`measure_train_ratio` (``perception_train_ratio``: the real loop against a bare step) and
:func:`measure_precision_speedup` (``perception_train_speedup``: bf16 against float32). Both
train on random in-memory tensors of the network's shapes; speed is reported, never asserted.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import Tensor

from dppt.hardware import bf16_supported
from dppt.perception.spatial_autoencoder import SpatialAutoencoderConfig
from dppt.perception.train import (
    PerceptionTrainConfig,
    _optimizer,
    _seeded_model,
    train_spatial_autoencoder,
)


def _random_set(model_config: SpatialAutoencoderConfig, n: int, seed: int
                ) -> tuple[Tensor, Tensor, np.ndarray]:
    """``n`` random inputs and targets of the network's shapes in sequences of 8: what the
    speed measurements train on (in memory, no dataset)."""
    gen = torch.Generator().manual_seed(seed)
    size, r = model_config.image_size, model_config.recon_size
    inputs = torch.randn(n, model_config.in_channels, size, size, generator=gen)
    targets = torch.rand(n, r, r, generator=gen)
    return inputs, targets, np.arange(n) // 8


def measure_train_ratio(model_config: SpatialAutoencoderConfig | None = None,
                        batch_size: int = 32, n_batches: int = 30, repeats: int = 3,
                        seed: int = 0) -> dict[str, float]:
    """``perception_train_ratio``: real training loop vs a bare step, images/s.

    Both run the same network with the same batch size on random in-memory tensors. The real
    loop is :func:`train_spatial_autoencoder` for one epoch of ``n_batches`` batches, timed by
    its own clock around the epoch loop (shuffling, gathering, smoothness penalty, loss
    bookkeeping, progress), i.e. without the one-off model construction, which is also reported
    (``train_call_images_per_second`` times the whole call). The bare loop repeats forward + MSE
    + backward + Adam step on one fixed batch, ``n_batches`` times. After a warm-up the two are
    timed alternately ``repeats`` times and the fastest of each is kept, so other jobs on the
    machine bias neither. design.md §10: speed is reported as this ratio, never asserted in a test.
    """
    model_config = model_config or SpatialAutoencoderConfig()
    n = batch_size * n_batches
    inputs, targets, sequence_ids = _random_set(model_config, n, seed)
    config = PerceptionTrainConfig(model=model_config, epochs=1, batch_size=batch_size, seed=seed)

    model = _seeded_model(model_config, seed).train()
    optimizer = _optimizer(model, config.lr, config.weight_decay)
    x, y = inputs[:batch_size], targets[:batch_size]

    def bare_step() -> None:
        _, recon = model(x)
        loss = torch.nn.functional.mse_loss(recon, y)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    warm = slice(0, 4 * batch_size)
    train_spatial_autoencoder(inputs[warm], targets[warm], sequence_ids[warm], config,
                              progress=False)
    for _ in range(4):
        bare_step()
    real, call, bare = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        _, history = train_spatial_autoencoder(inputs, targets, sequence_ids, config,
                                               progress=False)
        call.append(time.perf_counter() - start)
        real.append(history["seconds"])
        start = time.perf_counter()
        for _ in range(n_batches):
            bare_step()
        bare.append(time.perf_counter() - start)
    return {"perception_train_ratio": min(bare) / min(real),
            "train_images_per_second": n / min(real),
            "train_call_images_per_second": n / min(call),
            "bare_images_per_second": n / min(bare), "batch_size": batch_size,
            "ms_per_batch_train": 1000 * min(real) / n_batches,
            "ms_per_batch_bare": 1000 * min(bare) / n_batches}


def measure_precision_speedup(model_config: SpatialAutoencoderConfig | None = None,
                              batch_size: int = 32, n_batches: int = 20, repeats: int = 5,
                              seed: int = 0) -> dict[str, float | None]:
    """``perception_train_speedup``: training images/s in bf16 over float32, same batches.

    One epoch of :func:`train_spatial_autoencoder` on random in-memory tensors per precision,
    after a warm-up, timed alternately ``repeats`` times, fastest of each kept (design.md §10).
    None where the CPU has no native bf16 (then training stays float32 anyway).
    """
    if not bf16_supported("cpu"):
        return {"perception_train_speedup": None, "float32_images_per_second": None,
                "bf16_images_per_second": None}
    model_config = model_config or SpatialAutoencoderConfig()
    n = batch_size * n_batches
    inputs, targets, sequence_ids = _random_set(model_config, n, seed)
    configs = {p: PerceptionTrainConfig(model=model_config, epochs=1, batch_size=batch_size,
                                        seed=seed, precision=p) for p in ("float32", "bf16")}
    warm = slice(0, 4 * batch_size)
    for config in configs.values():
        train_spatial_autoencoder(inputs[warm], targets[warm], sequence_ids[warm], config,
                                  progress=False)
    best = {p: np.inf for p in configs}
    for _ in range(repeats):
        for p, config in configs.items():
            _, history = train_spatial_autoencoder(inputs, targets, sequence_ids, config,
                                                   progress=False)
            best[p] = min(best[p], history["seconds"])
    return {"perception_train_speedup": best["float32"] / best["bf16"],
            "float32_images_per_second": n / best["float32"],
            "bf16_images_per_second": n / best["bf16"]}
