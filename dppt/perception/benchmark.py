"""A held-out distractor benchmark: procedural objects no training set ever shows.

The paper's Fig. 7 and Table II measure ``f_p`` against distractors it never saw (the "unknown"
condition: −47 % throwing, −46 % grasping). Our ``unknown`` family is four fixed shapes, one of
them near the object's colour, too few to say how ``f_p`` fails. The benchmark
(docs/design.md §6):

* **Objects.** ``N_OBJECTS`` = 40 procedural objects (``bench_<i>``) from :data:`BENCHMARK_SEED`
  on their own random stream: 1-3 primitives each (box, sphere, cylinder, capsule, ellipsoid;
  2-10 cm long, capsules up to 13 cm; stacked or side by side), 30 % with a two-colour checker
  or gradient texture. Object ``i`` belongs to colour bin ``COLOUR_BINS[i % 4]``:
  ``object_hue`` (hue within ±15° of the object's yellow), ``near_hue`` (15-45° from it),
  ``table`` (within ±0.08 per RGB channel of the table) or ``other`` (≥ 45° from the yellow);
  every colour of an object (both texture colours too) comes from its bin.
* **Scenes.** For a held-out scene seed, the object stands where the ``none`` scene of that seed
  puts it (so benchmark errors are paired with the other conditions) and 1-4 objects of one
  colour bin (bin ``seed % 4``) stand on the table by the rule of ``Task.make_scene`` (x 0.3-1.6,
  y -0.4-0.7 m, ≥ 12 cm from the object, ≥ 10 cm apart), in both task regions.
* **Disjoint from training.** The ``paper`` variant trains on the ``known`` family only; the
  ``robust`` variant's pool is drawn from the dataset seed on another stream with another name
  prefix; :func:`check_disjoint` asserts that no training seed is the benchmark's and that no
  benchmark object equals a training object (tests/test_benchmark.py).
"""

from __future__ import annotations

import json
from typing import Any

import mujoco
import numpy as np

from dppt.perception.dataset import (
    COLOUR_BINS,
    DatasetConfig,
    bin_colour,
    procedural_model,
    procedural_objects,
    robust_pool,
    sample_distractors,
)
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import Scene, Task

BENCHMARK_SEED = 20_170_924  #: the benchmark's objects and placements (no training set uses it)
BENCHMARK_STREAM = 0xBE7C4  #: its random stream (the robust pool uses ``ROBUST_STREAM``)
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
