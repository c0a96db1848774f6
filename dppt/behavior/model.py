"""Trained behaviour super-layers, cached: ``load_behavior("grasp")`` gives a frozen ``g_b``.

A behaviour model is keyed by its dataset (behaviour, size, seed, generator config, scene) and
its VAE config. The first call trains it (minutes at paper size) and writes the checkpoint to the
cache outside git; later calls load and validate it. Profiles change sizes only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from dppt.behavior.dataset import TrajectoryDataset, blind_config, build_dataset
from dppt.behavior.vae import TrajectoryVAE, VAEConfig, train_vae
from dppt.checkpoint import load_checkpoint, save_checkpoint
from dppt.io import cache_dir, config_hash

PROFILES = ("tiny", "quick", "paper")


@dataclass(frozen=True)
class BehaviorProfile:
    """Sizes of one profile: dataset size and VAE epochs (everything else is the paper's)."""

    n_trajectories: int
    epochs: int


BEHAVIOR_PROFILES = {
    "tiny": BehaviorProfile(n_trajectories=400, epochs=4),
    "quick": BehaviorProfile(n_trajectories=3000, epochs=40),
    "paper": BehaviorProfile(n_trajectories=10_000, epochs=VAEConfig().epochs),
}


def profile_sizes(profile: str) -> BehaviorProfile:
    if profile not in BEHAVIOR_PROFILES:
        raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
    return BEHAVIOR_PROFILES[profile]


def vae_config(profile: str, **overrides) -> VAEConfig:
    return dataclasses.replace(VAEConfig(epochs=profile_sizes(profile).epochs), **overrides)


def checkpoint_stem(dataset: TrajectoryDataset, config: VAEConfig) -> Path:
    key = config_hash(dataset.key, config)
    return cache_dir() / "behavior" / f"vae-{dataset.behavior}-{key}"


def load_behavior(behavior: str, profile: str = "paper", seed: int = 0, progress: bool = True,
                  config: VAEConfig | None = None) -> tuple[TrajectoryVAE, dict]:
    """The trained (frozen, eval-mode) VAE of ``behavior`` and a dict of how it was made.

    Trains and caches it on first use. The returned info has ``dataset`` (the
    :class:`TrajectoryDataset`), ``checkpoint`` (path stem), ``trained`` (False if loaded),
    ``history`` (training curves, when trained now).
    """
    blind_config(behavior)  # validates the name
    sizes = profile_sizes(profile)
    dataset = build_dataset(behavior, sizes.n_trajectories, seed=seed, progress=progress)
    config = config or vae_config(profile, seed=seed)
    stem = checkpoint_stem(dataset, config)
    model = TrajectoryVAE(config)
    info = {"dataset": dataset, "checkpoint": stem, "profile": profile, "config": config}
    if stem.with_suffix(".pt").exists():
        load_checkpoint(stem, model, kind="trajectory_vae", config=config, data_hash=dataset.key)
        info.update(trained=False, history=None)
    else:
        train_idx, _ = dataset.split()
        model, history = train_vae(dataset.trajectories[train_idx], config, progress=progress)
        save_checkpoint(stem, model, kind="trajectory_vae", config=config,
                        data_hash=dataset.key, extra={"behavior": behavior, "profile": profile,
                                                      "train_seconds": history["train_seconds"]})
        info.update(trained=True, history=history)
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model, info
