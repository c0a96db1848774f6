"""Trained perception super-layers, cached: ``load_perception(variant, protocol)`` gives ``f_p``.

A perception model is identified by its training set's :class:`DatasetConfig` and its
:class:`PerceptionTrainConfig`, both made from a :class:`~dppt.protocols.PerceptionProtocol`
by :func:`perception_model` (the one place, so the perception stage, the robot tasks and the
cache keys always name the same model). Its cache key hashes both configs, the dataset's
content and the source of the training code (:mod:`dppt.fingerprint`); :func:`model_key`
gives the part that is known before anything is rendered. A truncated or corrupt checkpoint is
reported with its path and retrained.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dppt.checkpoint import CorruptCheckpoint, read_metadata
from dppt.fingerprint import code_fingerprint
from dppt.hardware import Hardware, compute_key, resolve
from dppt.io import CORRUPT_FILE_ERRORS, cache_dir, config_hash, discard_corrupt
from dppt.perception.checkpoints import load_spatial_autoencoder, save_spatial_autoencoder
from dppt.perception.dataset import DatasetConfig, PerceptionDataset, build_dataset, dataset_path
from dppt.perception.spatial_autoencoder import SpatialAutoencoder, SpatialAutoencoderConfig
from dppt.perception.train import PerceptionTrainConfig, train_spatial_autoencoder
from dppt.protocols import PERCEPTION_VARIANTS, PerceptionProtocol, make_protocol, training_seed


def perception_model(variant: str, protocol: PerceptionProtocol | str = "paper"
                     ) -> tuple[DatasetConfig, PerceptionTrainConfig]:
    """The training set's and the training's configs of ``variant`` under a protocol, on this
    process's resolved device and precision (:func:`dppt.hardware.resolve`).

    The network starts with the protocol's softmax temperature
    (``PerceptionProtocol.initial_temperature``, 0.05) rather than the architecture config's
    default 0.1 (docs/design.md §6, *Network*; docs/decisions.md, *Spatial autoencoder*).
    """
    if variant not in PERCEPTION_VARIANTS:
        raise ValueError(f"variant must be one of {PERCEPTION_VARIANTS}, got {variant!r}")
    p = make_protocol("perception", protocol) if isinstance(protocol, str) else protocol
    network = SpatialAutoencoderConfig(initial_temperature=p.initial_temperature)
    hw = resolve()
    return (DatasetConfig(variant=variant, n_base=p.n_base, n_variants=p.n_variants,
                          seed=p.seed),
            PerceptionTrainConfig(model=network, epochs=p.epochs, batch_size=p.batch_size,
                                  lr=p.lr, smoothness_weight=p.smoothness_weight,
                                  seed=training_seed(p.seed, p.draw),
                                  restart_above_cm=p.restart_above_cm or None,
                                  device=hw.device, precision=hw.precision))


def training_code() -> str:
    """Fingerprint of the code that trains a model (not the dataset's, which its key holds)."""
    return code_fingerprint(["dppt.perception.model"])


def model_key(data: DatasetConfig, train: PerceptionTrainConfig) -> dict[str, str]:
    """What a trained model depends on, computable before rendering or training anything: the
    dataset, the training config and code, and the compute class outside the reference's
    (:func:`dppt.hardware.compute_key`; the dataset is the same in every class)."""
    return {"dataset": data.key(),
            "train": config_hash(train, training_code(), *_compute(train))}


def _compute(train: PerceptionTrainConfig) -> tuple[str, ...]:
    return compute_key(Hardware(train.device, train.precision))


def checkpoint_stem(variant: str, config: PerceptionTrainConfig, content_hash: str) -> Path:
    """Cache location of the model trained with ``config`` on data of ``content_hash``."""
    key = config_hash(config, content_hash, training_code(), *_compute(config))
    return cache_dir() / "perception" / f"sae-{variant}-{key}"


def _load(stem: Path, config: PerceptionTrainConfig, content_hash: str
          ) -> SpatialAutoencoder | None:
    """The cached model at ``stem``, or None (absent, or corrupt: then deleted with a warning)."""
    if not stem.with_suffix(".pt").exists():
        return None
    try:
        return load_spatial_autoencoder(stem, config.model, content_hash)
    except CorruptCheckpoint as err:
        discard_corrupt(err.path, err, stem.with_suffix(".pt"), stem.with_suffix(".json"))
        return None


def _cached_hash(data_config: DatasetConfig) -> str | None:
    """The content hash of the cached dataset of ``data_config`` from its metadata alone, or
    None (not cached, or unreadable: :func:`build_dataset` then reports and rebuilds it). The
    metadata is not verified: a corrupt one names no cached model, and then
    :func:`build_dataset` verifies the whole file."""
    path = dataset_path(data_config)
    if not path.exists():
        return None
    try:
        with np.load(path) as npz:
            return json.loads(str(npz["meta"]))["content_hash"]
    except CORRUPT_FILE_ERRORS:
        return None


def cached_stem(variant: str, protocol: PerceptionProtocol | str = "paper") -> Path | None:
    """The checkpoint stem :func:`load_perception` loads for a variant (its ``.pt`` may not
    exist yet), or None when its dataset is not cached."""
    data_config, train_config = perception_model(variant, protocol)
    content_hash = _cached_hash(data_config)
    return None if content_hash is None else checkpoint_stem(variant, train_config,
                                                             content_hash)


def load_perception(variant: str, protocol: PerceptionProtocol | str = "paper",
                    progress: bool = False) -> SpatialAutoencoder:
    """The trained spatial autoencoder ``f_p`` of a variant (eval mode, for frozen use).

    A cached model is found from the dataset file's metadata alone, without loading its
    images; otherwise the dataset is built (or loaded) and the model trained and cached.
    """
    data_config, train_config = perception_model(variant, protocol)
    content_hash = _cached_hash(data_config)
    if content_hash is not None:
        model = _load(checkpoint_stem(variant, train_config, content_hash), train_config,
                      content_hash)
        if model is not None:
            return model
    model, _, _ = train_or_load(build_dataset(data_config, progress), train_config, progress)
    return model


def train_or_load(data: PerceptionDataset, config: PerceptionTrainConfig,
                  progress: bool = True, use_cache: bool = True,
                  on_epoch: Callable[[int, SpatialAutoencoder], dict[str, float]] | None = None
                  ) -> tuple[SpatialAutoencoder, dict[str, Any], bool]:
    """The model trained on ``data`` with ``config``: from the cache, or trained and cached.

    ``on_epoch`` is passed to :func:`train_spatial_autoencoder` (its values are part of the
    cached history). Returns ``(model in eval mode, training history, whether it came from the
    cache)``.
    """
    stem = checkpoint_stem(data.config.variant, config, data.content_hash)
    if use_cache and (model := _load(stem, config, data.content_hash)) is not None:
        return model, read_metadata(stem)["extra"]["history"], True
    model, history = train_spatial_autoencoder(data.inputs(progress), data.target_tensor(),
                                               data.sequence_ids, config, progress, on_epoch,
                                               positions=data.object_pos[:, :2])
    if use_cache:
        save_spatial_autoencoder(stem, model, data_hash=data.content_hash,
                                 extra={"history": history, "train_config": config})
    return model, history, False


__all__ = ["cached_stem", "checkpoint_stem", "load_perception", "model_key", "perception_model",
           "train_or_load"]
