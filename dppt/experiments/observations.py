"""Observations rendered once: scene streams, the observation store, the process's tasks
(docs/design.md §8, *Render once*).

An observation does not depend on the policy, so:

- training scenes come from a stream of their own per (task, placement, condition, seed,
  iteration) (:func:`training_batch`), not from the policy search's generator: every policy
  search, perception variant and world of a seed meets the same scenes (common random numbers);
- the states ``[n, 16]`` (float64) of a :class:`Batch` are stored once per ``f_p`` model under
  ``<cache>/observations/`` (:class:`Observer`), keyed by the batch, the render code's
  fingerprint and the perception model's cache key (:func:`perception_key`), each with its
  digest; a truncated or altered entry is reported and rebuilt (:func:`load_entry`);
- :func:`plan_fill` and :func:`run_fill` render each missing batch once and encode it with every
  perception model that needs it; tasks live for the process (:func:`shared_task`).
"""

from __future__ import annotations

import functools
import io
import os
import zlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dppt.fingerprint import code_fingerprint
from dppt.hardware import resolve
from dppt.io import (
    CORRUPT_FILE_ERRORS,
    CorruptArtefact,
    cache_dir,
    config_hash,
    discard_corrupt,
    read_verified,
    write_artefact,
)
from dppt.network import perceive
from dppt.perception import benchmark
from dppt.perception.model import load_perception, model_key, perception_model
from dppt.seeding import TRAINING_SCENES_STREAM, pixel_noise_seed
from dppt.sim.camera import finish, resize_uint8
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import Scene, Task
from dppt.threads import torch_threads

#: bump when the layout of a store entry changes (part of every key)
STORE_FORMAT = 1
#: the modules whose code fixes an image: the tasks' scenes and cameras, the benchmark objects
RENDER_MODULES = ("dppt.sim.tasks", "dppt.perception.benchmark")
#: an environment variable that moves the store out of the cache (``dppt bench``'s cold store)
STORE_ENV = "DPPT_OBSERVATION_STORE"


@dataclass(frozen=True)
class Batch:
    """Scenes whose states are computed and stored together: one training iteration's
    attempts, or one evaluation condition's scenes."""

    task: str
    world: str  #: ``sim`` or ``robot``
    placement: str  #: ``dppt.sim.tasks.PLACEMENTS``
    condition: str  #: ``none``, ``known``, ``unknown`` or ``benchmark``
    seeds: tuple[int, ...]  #: the scenes' seeds

    @property
    def key(self) -> str:
        """The batch's store key: the batch and the fingerprint of the code that renders it."""
        return config_hash("dppt-observations", STORE_FORMAT, self, render_code())


def _crc(text: str) -> int:
    return zlib.crc32(text.encode())


def training_batch(task: str, world: str, placement: str, seed: int, iteration: int, n: int,
                   condition: str = "none") -> Batch:
    """The ``n`` training scenes of ``iteration`` of a run of ``seed``: a stream of their own
    per (task, placement, condition, seed, iteration), the same in both worlds."""
    rng = np.random.default_rng([TRAINING_SCENES_STREAM, _crc(task), _crc(placement),
                                 _crc(condition), int(seed), int(iteration)])
    seeds = rng.integers(0, 2**31 - 1, n)
    return Batch(task, world, placement, condition, tuple(int(s) for s in seeds))


def render_code() -> str:
    """Fingerprint of :data:`RENDER_MODULES` (editing the camera invalidates every entry)."""
    return code_fingerprint(RENDER_MODULES)


@functools.lru_cache(maxsize=4)
def frozen_perception(variant: str, profile: str) -> torch.nn.Module:
    """The trained (frozen) spatial autoencoder of a variant, once per process, on the resolved
    device (:mod:`dppt.hardware`: batched inference runs there)."""
    return load_perception(variant, profile).to(resolve().device)


def perception_key(variant: str, profile: str) -> str:
    """A short name of the perception model of ``variant`` under ``profile``: its cache key
    (training set, training config with this process's device and precision, code)."""
    return config_hash(model_key(*perception_model(variant, profile)))


# ----------------------------------------------------------------------------------- tasks
def new_task(name: str, world: str, placement: str, benchmark_objects: bool = False) -> Task:
    """A task in ``world`` (with the held-out benchmark's objects when ``benchmark_objects``)."""
    if benchmark_objects:
        return benchmark.benchmark_task(name, placement)
    return make_task(name, world, placement=placement)


#: how many tasks a process keeps (about 30 MB each: model, renderer, rollout pool); a run
#: uses at most three
POOL_SIZE = 8
_POOL: OrderedDict[tuple[str, str, str, bool], Task] = OrderedDict()


def shared_task(name: str, world: str, placement: str, benchmark_objects: bool = False) -> Task:
    """This process's task of these arguments: its renderer and rollout pool are built once
    and kept for later runs (the :data:`POOL_SIZE` most recently used tasks; an older one is
    closed; ``dppt.sim.lifecycle`` closes the rest at exit). Tasks keep no state between uses
    (every render and rollout starts from ``Task.place``)."""
    key = (name, world, placement, benchmark_objects)
    task = _POOL.pop(key, None) or new_task(*key)
    _POOL[key] = task
    while len(_POOL) > POOL_SIZE:
        _POOL.popitem(last=False)[1].close()
    return task


def batch_task(batch: Batch, shared: bool = True) -> Task:
    """The task that renders ``batch`` (the benchmark condition's model holds its objects)."""
    make = shared_task if shared else new_task
    return make(batch.task, batch.world, batch.placement, batch.condition == benchmark.FAMILY)


def scenes(batch: Batch, task: Task) -> list[Scene]:
    """The batch's scenes (``task`` is :func:`batch_task`'s)."""
    if batch.condition == benchmark.FAMILY:
        return [benchmark.benchmark_scene(task, s) for s in batch.seeds]
    return task.make_scenes(np.asarray(batch.seeds), batch.condition)


# ------------------------------------------------------------------------------ rendering
def render(batch: Batch, task: Task) -> tuple[np.ndarray, int]:
    """The batch's 200x200x3 ``uint8`` images before noise (``[n, 200, 200, 3]``) and how many
    renders they took: scenes of the same layout (a fixed object without distractors) are
    rendered once, their noise differs."""
    layouts: dict[tuple[bytes, tuple], np.ndarray] = {}
    images = []
    for scene in scenes(batch, task):
        layout = (np.asarray(scene.object_pos).tobytes(), scene.distractors)
        if layout not in layouts:
            layouts[layout] = resize_uint8(task.render(scene))
        images.append(layouts[layout])
    return np.stack(images), len(layouts)


def network_inputs(batch: Batch, task: Task, images: np.ndarray) -> np.ndarray:
    """The network inputs of :func:`render`'s images: the world's pixel noise (seeded per scene,
    as ``Task.observe`` does) and mean-centring; ``[n, 200, 200, 3]`` float32."""
    p = task.world.p
    noise = p.image_noise_std if p else 0.0
    return np.stack([finish(image, noise, pixel_noise_seed(seed))
                     for image, seed in zip(images, batch.seeds, strict=True)])


def encode(perception: torch.nn.Module, batch: Batch, task: Task, images: np.ndarray
           ) -> np.ndarray:
    """``s = f_p(o)`` of a batch's images, one thread, the whole batch at once: ``[n, 16]``."""
    with torch_threads(1):
        return perceive(perception, network_inputs(batch, task, images))


# ---------------------------------------------------------------------------------- store
def store_dir() -> Path:
    """``<cache>/observations`` (or ``$DPPT_OBSERVATION_STORE``)."""
    moved = os.environ.get(STORE_ENV)
    return Path(moved) if moved else cache_dir() / "observations"


def entry_path(batch: Batch, model: str) -> Path:
    """Where the states of ``batch`` under perception model ``model`` are stored."""
    return store_dir() / f"{batch.key}-{model}.npy"


def load_entry(path: Path) -> np.ndarray | None:
    """A stored entry, or None (absent; or truncated, altered or unreadable: reported with its
    path and deleted, so the caller rebuilds it). Its digest is checked (``dppt.io``)."""
    try:
        return np.load(io.BytesIO(read_verified(path)), allow_pickle=False)
    except FileNotFoundError:
        return None
    except (CorruptArtefact, *CORRUPT_FILE_ERRORS) as err:
        discard_corrupt(path, err)
        return None


def save_entry(path: Path, states: np.ndarray) -> None:
    """Store an entry with its digest (``dppt.io.write_artefact``)."""
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(states, np.float64))
    write_artefact(path, buffer.getvalue())


def usage() -> dict[str, int]:
    """The store's size on disk: ``entries`` and ``bytes`` (entries and their digests)."""
    files = [f for f in store_dir().glob("*") if f.is_file()]
    return {"entries": sum(f.suffix == ".npy" for f in files),
            "bytes": sum(f.stat().st_size for f in files)}


class Observer:
    """The states of scene batches under one perception model, for one run.

    ``shared``: read and write the store and use the process's tasks (the default); else
    render every batch afresh with tasks of its own (the per-trial path, kept for
    ``dppt bench``). Shared, a batch is observed once per observer (then kept in memory).
    :attr:`renders` counts the scenes this observer rendered.
    """

    def __init__(self, perception: torch.nn.Module, model: str, shared: bool = True) -> None:
        self.perception, self.model, self.shared = perception, model, shared
        self.renders = 0
        self._seen: dict[Batch, np.ndarray] = {}
        self._tasks: dict[tuple[str, str, str, bool], Task] = {}

    def task(self, batch: Batch) -> Task:
        if self.shared:
            return batch_task(batch)
        key = (batch.task, batch.world, batch.placement, batch.condition == benchmark.FAMILY)
        if key not in self._tasks:
            self._tasks[key] = batch_task(batch, shared=False)
        return self._tasks[key]

    def scenes(self, batch: Batch) -> list[Scene]:
        return scenes(batch, self.task(batch))

    def states(self, batch: Batch) -> np.ndarray:
        """``[n, 16]`` states of the batch's scenes: stored, or rendered, encoded and stored."""
        if not self.shared:  # today's cost: every observation rendered when it is made
            return self._states(batch)
        if batch not in self._seen:
            self._seen[batch] = self._states(batch)
        return self._seen[batch]

    def _states(self, batch: Batch) -> np.ndarray:
        path = entry_path(batch, self.model)
        if self.shared and (states := load_entry(path)) is not None:
            return states
        task = self.task(batch)
        images, renders = render(batch, task)
        self.renders += renders
        states = encode(self.perception, batch, task, images)
        if self.shared:
            save_entry(path, states)
        return states

    def close(self) -> None:
        """Close the tasks of the per-trial path (shared tasks live for the process)."""
        for task in self._tasks.values():
            task.close()
        self._tasks.clear()


# ------------------------------------------------------------------------------------ fill
@dataclass(frozen=True)
class FillJob:
    """Batches to render once and encode under each named perception model (a worker's unit):
    ``models`` maps ``(variant, profile)`` to :func:`perception_key` for every batch's
    ``needs``."""

    batches: tuple[Batch, ...]
    needs: tuple[tuple[tuple[str, str], ...], ...]  #: per batch, the (variant, profile)s


def missing(needs: dict[Batch, set[tuple[str, str]]]) -> dict[Batch, set[tuple[str, str]]]:
    """The ``(variant, profile)``s of each batch whose entry is not in the store yet."""
    out: dict[Batch, set[tuple[str, str]]] = {}
    keys = {m: perception_key(*m) for models in needs.values() for m in models}
    for batch, models in needs.items():
        todo = {m for m in models if not entry_path(batch, keys[m]).exists()}
        if todo:
            out[batch] = todo
    return out


def plan_fill(needs: dict[Batch, set[tuple[str, str]]], batches_per_job: int = 48
              ) -> list[FillJob]:
    """Jobs of at most ``batches_per_job`` batches, grouped by task, world, placement and
    condition (a worker then builds few tasks)."""
    order = sorted(needs, key=lambda b: (b.task, b.world, b.placement, b.condition, b.seeds))
    jobs = []
    for i in range(0, len(order), batches_per_job):
        chunk = tuple(order[i:i + batches_per_job])
        jobs.append(FillJob(chunk, tuple(tuple(sorted(needs[b], key=repr)) for b in chunk)))
    return jobs


def run_fill(job: FillJob) -> dict[str, Any]:
    """Render each batch of ``job`` once and encode it under each model it needs.

    Returns ``{"entries": {file name: states}, "renders": n}``; the caller stores the entries
    (:func:`store_entries`), so a worker needs no shared file system.
    """
    entries: dict[str, np.ndarray] = {}
    renders = 0
    keys = {m: perception_key(*m) for models in job.needs for m in models}
    for batch, models in zip(job.batches, job.needs, strict=True):
        task = batch_task(batch)
        images, rendered = render(batch, task)
        renders += rendered
        for model in models:
            states = encode(frozen_perception(*model), batch, task, images)
            entries[entry_path(batch, keys[model]).name] = states
    return {"entries": entries, "renders": renders}


def store_entries(entries: dict[str, np.ndarray]) -> None:
    for name, states in entries.items():
        save_entry(store_dir() / name, states)


def fill_needs(pairs: Sequence[tuple[Batch, tuple[str, str]]]
               ) -> dict[Batch, set[tuple[str, str]]]:
    """``(batch, (variant, profile))`` pairs -> the models each batch needs."""
    needs: dict[Batch, set[tuple[str, str]]] = {}
    for batch, model in pairs:
        needs.setdefault(batch, set()).add(model)
    return needs


__all__ = ["Batch", "FillJob", "Observer", "RENDER_MODULES", "entry_path",
           "fill_needs", "frozen_perception", "missing", "perception_key", "plan_fill",
           "render_code", "run_fill", "shared_task", "store_entries", "training_batch",
           "usage"]
