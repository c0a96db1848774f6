"""A held-out distractor benchmark: procedural objects no training set ever shows (beyond the
paper; docs/design.md §6, *Held-out distractor benchmark*).

- **Objects** (:func:`benchmark_objects`): ``N_OBJECTS`` procedural objects (``bench_<i>``)
  from ``BENCHMARK_SEED`` on their own stream ``BENCHMARK_STREAM`` (:mod:`dppt.seeding`);
  object ``i`` has colour bin :func:`colour_bin` ``(i)`` (``COLOUR_BINS[i % 4]``: ``object_hue``,
  ``near_hue``, ``table``, ``other``; :func:`dppt.perception.objects.bin_colour`).
- **Scenes** (:func:`benchmark_scene`): for a held-out scene seed, the object where the ``none``
  scene of that seed puts it (errors paired with the other conditions) and 1-4 objects of bin
  ``seed % 4`` placed by the rule of ``Task.make_scene``, in both task regions.
- **Disjoint from training** (:func:`check_disjoint`, tests/test_benchmark.py): no training
  seed is the benchmark's and no benchmark object equals a training object.
- :func:`summary`: median, p90 and ``share_over_3cm`` (errors above ``THRESHOLD_CM``).
"""

from __future__ import annotations

import json
from typing import Any

import mujoco
import numpy as np

from dppt.perception.dataset import DatasetConfig, sample_distractors
from dppt.perception.frames import robust_pool
from dppt.perception.objects import COLOUR_BINS, bin_colour, procedural_model, procedural_objects
from dppt.seeding import BENCHMARK_SEED, BENCHMARK_STREAM
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import Scene, Task

N_OBJECTS = 40  #: 10 per colour bin
PREFIX = "bench"
FAMILY = "benchmark"  #: the distractor condition's name (beside none / known / unknown)
THRESHOLD_CM = 3.0  #: a read-out error above this counts as a failure (``share_over_3cm``)


def benchmark_objects(seed: int = BENCHMARK_SEED, n: int = N_OBJECTS) -> list[dict[str, Any]]:
    """The benchmark's object descriptions (JSON-able), each with its ``colour_bin``."""
    objects = procedural_objects(n, seed, lambda rng, i: bin_colour(rng, colour_bin(i)),
                                 prefix=PREFIX, stream=BENCHMARK_STREAM)
    return [{**o, "colour_bin": colour_bin(i)} for i, o in enumerate(objects)]


def colour_bin(i: int) -> str:
    """The colour bin of benchmark object ``i`` (and of the scenes of seed ``i``)."""
    return COLOUR_BINS[i % len(COLOUR_BINS)]


def benchmark_model(seed: int = BENCHMARK_SEED) -> mujoco.MjModel:
    """The perturbed ``robot`` world with the benchmark objects added (parked below the floor)."""
    return procedural_model(benchmark_objects(seed))


def benchmark_task(name: str, placement: str = "whole_region",
                   seed: int = BENCHMARK_SEED) -> Task:
    """A ``robot``-world task whose model holds the benchmark objects."""
    task = make_task(name, "robot", placement=placement)
    task.use_model(benchmark_model(seed))
    return task


def benchmark_scene(task: Task, scene_seed: int, seed: int = BENCHMARK_SEED) -> Scene:
    """The benchmark scene of ``scene_seed``: the object where ``task.make_scene(scene_seed)``
    puts it, 1-4 benchmark objects of colour bin ``scene_seed % 4``."""
    obj = task.make_scene(scene_seed, "none").object_pos
    rng = np.random.default_rng([int(scene_seed), int(seed), BENCHMARK_STREAM])
    bin_ = colour_bin(scene_seed)
    names = [f"{PREFIX}_{i}" for i in range(N_OBJECTS) if colour_bin(i) == bin_]
    names = [str(n) for n in rng.permutation(names)]
    placed = sample_distractors(rng, obj[:2], names, int(rng.integers(1, 5)))
    return Scene(int(scene_seed), obj, placed, FAMILY)


def scene_bin(scene: Scene) -> str:
    return colour_bin(scene.seed)


def summary(errors_cm: np.ndarray) -> dict[str, float]:
    """``median_cm``, ``p90_cm`` and ``share_over_3cm`` of read-out errors."""
    e = np.asarray(errors_cm, float)
    return {"median_cm": float(np.median(e)), "p90_cm": float(np.percentile(e, 90)),
            "share_over_3cm": float(np.mean(e > THRESHOLD_CM))}


def check_disjoint(configs: list[DatasetConfig], seed: int = BENCHMARK_SEED) -> None:
    """Raise if a training set could show a benchmark object: a dataset seed equal to the
    benchmark's, or a procedural training object equal (parts and colours) to a benchmark one."""
    bench = {_signature(o) for o in benchmark_objects(seed)}
    for config in configs:
        if config.seed == seed:
            raise ValueError(f"dataset seed {config.seed} is the benchmark's seed")
        if config.variant == "robust":
            shared = bench & {_signature(o) for o in robust_pool(config)}
            if shared:
                raise ValueError(f"{len(shared)} robust training objects equal benchmark ones")


def _signature(obj: dict[str, Any]) -> str:
    return json.dumps(obj["parts"], sort_keys=True)


__all__ = ["BENCHMARK_SEED", "FAMILY", "N_OBJECTS", "THRESHOLD_CM", "benchmark_model",
           "benchmark_objects", "benchmark_scene", "benchmark_task", "check_disjoint",
           "colour_bin", "scene_bin", "summary"]
