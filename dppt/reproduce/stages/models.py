"""The models the stages load, named by cache key without training anything (:func:`vae_key`,
:func:`perception_dependency`), and the behaviour VAEs a stage trains on its workers before its
trials (:func:`train_vaes`) (docs/design.md §9, *Cache, checkpoints*).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from dppt.behavior.model import checkpoint_stem, load_behavior
from dppt.io import cache_dir
from dppt.perception.model import model_key, perception_model
from dppt.reproduce.stages.base import pre_work
from dppt.reproduce.sweep import Trial


def vae_key(spec: Any) -> str:
    """The cache key (checkpoint name) of a behaviour model, without training it."""
    return checkpoint_stem(spec).name


def vae_file(key: str) -> Path:
    """The weights file of the behaviour model of cache key ``key`` (:func:`vae_key`)."""
    return cache_dir() / "behavior" / f"{key}.pt"


def train_vaes(stage: str, specs: Iterable[Any], jobs: int = 1, backend: str = "loky",
               ray_address: str | None = None, progress: bool = False) -> dict[str, Any]:
    """Train the VAEs among the behaviour-model ``specs`` that the cache lacks, ``jobs`` at a
    time, each in a worker: a VAE always trains on one torch thread
    (:func:`dppt.behavior.vae.train_vae`), so these are the networks a serial run trains.
    Returns ``{"trained": n, "seconds": s}``."""
    todo = [Trial(stage, _train_behavior, s) for s in dict.fromkeys(specs)
            if s.kind == "vae" and not vae_file(vae_key(s)).exists()]
    start = time.perf_counter()
    for _ in pre_work(todo, f"{stage} models", "model", jobs, backend, ray_address, progress):
        pass
    return {"trained": len(todo), "seconds": round(time.perf_counter() - start, 3)}


def _train_behavior(spec: Any) -> None:
    """Train (or load) one behaviour model in this process: a job of :func:`train_vaes`."""
    load_behavior(spec, progress=False)


def perception_dependency(variant: str, protocol: Any) -> dict[str, str]:
    """Cache keys of a perception model (training set, training config and code), computed
    without rendering or training anything."""
    return model_key(*perception_model(variant, protocol))


def behavior_spec(config: Any) -> Any:
    """The behaviour model a robot run, reaching trial or measure trial loads."""
    return (getattr(config, "behavior_model", None) or getattr(config, "model", None)
            or config.behavior)
