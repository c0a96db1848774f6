"""Trained behaviour super-layers, cached: ``load_behavior(spec)`` gives a frozen ``g_b``.

A behaviour model is identified by a :class:`BehaviorModel` spec: the behaviour, its dataset
(size, seed), its kind (the trajectory VAE, or the PCA baseline of
:mod:`dppt.behavior.linear`) and its VAE config, all taken from a
:class:`~dppt.protocols.BehaviorProtocol` (:func:`behavior_model`). Its cache key
(:func:`model_key`) hashes the dataset's key, the kind, the VAE config and the source of the
modules that train it (:mod:`dppt.fingerprint`), so it can be
computed without training anything and changes when the training code does. The first
:func:`load_behavior` trains it (minutes at the paper size) and writes the checkpoint to the
cache outside git; later calls load and validate it. A truncated or corrupt checkpoint is
reported with its path and retrained. A PCA model is fitted on each load (a fraction of a
second) and has no checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dppt.behavior.dataset import TrajectoryDataset, blind_config, build_dataset, dataset_key
from dppt.behavior.linear import LinearTrajectoryModel, fit_linear
from dppt.behavior.vae import TrajectoryVAE, VAEConfig, train_vae
from dppt.checkpoint import CorruptCheckpoint, load_checkpoint, save_checkpoint
from dppt.fingerprint import code_fingerprint
from dppt.hardware import Hardware, compute_key, resolve
from dppt.io import cache_dir, config_hash, discard_corrupt
from dppt.protocols import BehaviorProtocol, make_protocol, training_seed

MODEL_KINDS = ("vae", "pca")


@dataclass(frozen=True)
class BehaviorModel:
    """Everything one trained behaviour model depends on (besides the code).

    ``kind``: ``vae`` (the trajectory VAE of ``vae``) or ``pca`` (the linear baseline of
    ``vae.latent_dim`` components, fitted on the same training split; the other fields of
    ``vae`` are unused).
    """

    behavior: str
    n_trajectories: int
    seed: int
    vae: VAEConfig
    kind: str = "vae"

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"kind must be one of {MODEL_KINDS}, got {self.kind!r}")


def behavior_model(behavior: str, protocol: BehaviorProtocol | str = "paper",
                   kind: str = "vae") -> BehaviorModel:
    """The model of ``behavior`` that a behaviour protocol (or a profile's default) trains,
    on this process's resolved device and precision (:func:`dppt.hardware.resolve`): the
    dataset of ``seed``, the networks of training draw ``draw``; ``kind`` ``pca``: the linear
    baseline of ``latent_dim`` components on the same dataset."""
    blind_config(behavior)  # validates the name
    p = make_protocol("behavior", protocol) if isinstance(protocol, str) else protocol
    hw = resolve()
    vae = VAEConfig(latent_dim=p.latent_dim, kl_weight=p.kl_weight, epochs=p.epochs,
                    batch_size=p.batch_size, lr=p.lr, seed=training_seed(p.seed, p.draw),
                    device=hw.device, precision=hw.precision)
    return BehaviorModel(behavior, p.n_trajectories, p.seed, vae, kind)


def model_key(spec: BehaviorModel, data_key: str | None = None) -> str:
    """The cache key of a behaviour model: data key, kind, VAE config, training code, and the
    compute class outside the reference's (:func:`dppt.hardware.compute_key`)."""
    data = data_key or dataset_key(spec.behavior, spec.n_trajectories, spec.seed)
    return config_hash(data, spec.kind, spec.vae, code_fingerprint(["dppt.behavior.model"]),
                       *compute_key(Hardware(spec.vae.device, spec.vae.precision)))


def checkpoint_stem(spec: BehaviorModel, data_key: str | None = None) -> Path:
    """Where the checkpoint of ``spec`` is cached (``data_key``: its dataset's, if known)."""
    return cache_dir() / "behavior" / f"{spec.kind}-{spec.behavior}-{model_key(spec, data_key)}"


def load_behavior(spec: BehaviorModel | str, protocol: BehaviorProtocol | str = "paper",
                  progress: bool = True
                  ) -> tuple[TrajectoryVAE | LinearTrajectoryModel, dict[str, Any]]:
    """The trained (frozen, eval-mode) model of a spec and a dict of how it was made.

    ``spec`` is a :class:`BehaviorModel` or a behaviour name (then the model of ``protocol``,
    a protocol or a profile name). Trains and caches it on first use. The returned info has
    ``dataset`` (the :class:`TrajectoryDataset`), ``checkpoint`` (path stem), ``key``,
    ``trained`` (False if loaded), ``history`` (training curves, when trained now), ``config``.
    """
    if isinstance(spec, str):
        spec = behavior_model(spec, protocol)
    dataset: TrajectoryDataset = build_dataset(spec.behavior, spec.n_trajectories,
                                               seed=spec.seed, progress=progress)
    stem = checkpoint_stem(spec, dataset.key)
    info = {"dataset": dataset, "checkpoint": stem, "key": stem.name, "config": spec.vae,
            "spec": spec}
    if spec.kind == "pca":
        train_idx, _ = dataset.split()
        return fit_linear(dataset.trajectories[train_idx], spec.vae), {
            **info, "trained": True, "history": None}
    model = TrajectoryVAE(spec.vae)
    loaded = False
    if stem.with_suffix(".pt").exists():
        try:
            load_checkpoint(stem, model, kind="trajectory_vae", config=spec.vae,
                            data_hash=dataset.key)
            info.update(trained=False, history=None)
            loaded = True
        except CorruptCheckpoint as err:
            discard_corrupt(err.path, err, stem.with_suffix(".json"), stem.with_suffix(".pt"))
            model = TrajectoryVAE(spec.vae)
    if not loaded:
        train_idx, test_idx = dataset.split()
        model, history = train_vae(dataset.trajectories[train_idx], spec.vae, progress=progress,
                                   held_out=dataset.trajectories[test_idx])
        save_checkpoint(stem, model, kind="trajectory_vae", config=spec.vae,
                        data_hash=dataset.key, extra={"behavior": spec.behavior,
                                                      "train_seconds": history["train_seconds"],
                                                      "history": history})
        info.update(trained=True, history=history)
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model, info


__all__ = ["MODEL_KINDS", "BehaviorModel", "behavior_model", "checkpoint_stem", "load_behavior",
           "model_key"]
