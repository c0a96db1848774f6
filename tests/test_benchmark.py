"""The held-out distractor benchmark: disjoint from training, reproducible, every bin populated."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dppt.perception import benchmark
from dppt.perception.dataset import DatasetConfig
from dppt.perception.frames import VariantRenderer, robust_pool
from dppt.perception.model import perception_model
from dppt.perception.objects import COLOUR_BINS, hue_degrees, hue_distance, material_rgb
from dppt.protocols import PROFILE_NAMES


def _colours(obj: dict) -> list[list[float]]:
    parts = obj["parts"]
    return ([p["rgba"][:3] for p in parts]
            + [p["texture"]["rgb2"] for p in parts if "texture" in p])


def _extent(part: dict) -> float:
    """Longest dimension of a primitive (m)."""
    size = part["size"]
    if part["type"] == "capsule":
        return 2 * (size[0] + size[1])
    if part["type"] == "cylinder":
        return 2 * max(size[0], size[1])
    return 2 * max(size)


def test_no_benchmark_object_or_seed_in_any_training_set():
    configs = [perception_model(v, profile)[0] for v in ("paper", "robust")
               for profile in PROFILE_NAMES]
    benchmark.check_disjoint(configs)  # raises on a shared seed or a shared object
    assert all(c.seed != benchmark.BENCHMARK_SEED for c in configs)
    bench = benchmark.benchmark_objects()
    for config in configs:
        if config.variant != "robust":
            continue
        pool = robust_pool(config)
        assert not {o["name"] for o in pool} & {o["name"] for o in bench}
        # no training object has a benchmark object's geometry
        sizes = {tuple(p["size"]) for o in bench for p in o["parts"]}
        assert not sizes & {tuple(p["size"]) for o in pool for p in o["parts"]}
        # the renderer's distractor names are the training pool and the known family only
        with VariantRenderer(dataclasses.replace(config, n_base=2, n_variants=1)) as r:
            assert not any(n.startswith("bench_") for n in r.procedural + r.known)
    # the check can fail: a training set drawn from the benchmark's seed is refused
    with pytest.raises(ValueError, match="benchmark's seed"):
        benchmark.check_disjoint([DatasetConfig(variant="robust",
                                                seed=benchmark.BENCHMARK_SEED)])


def test_benchmark_is_identical_across_runs_for_a_seed():
    assert benchmark.benchmark_objects() == benchmark.benchmark_objects()
    assert benchmark.benchmark_objects(seed=1) != benchmark.benchmark_objects()
    images = []
    for _ in range(2):
        with benchmark.benchmark_task("grasp") as task:
            scenes = [benchmark.benchmark_scene(task, s) for s in range(700_000, 700_003)]
            images.append([task.render(s) for s in scenes])
            assert all(1 <= len(s.distractors) <= 4 for s in scenes)
            for s in scenes:  # ≥ 12 cm from the object, on the table
                gaps = [np.hypot(*np.subtract(xy, s.object_pos[:2])) for _, xy in s.distractors]
                assert min(gaps) > 0.12
    np.testing.assert_array_equal(np.stack(images[0]), np.stack(images[1]))


def test_every_colour_bin_is_populated_and_coloured_as_named():
    objects = benchmark.benchmark_objects()
    assert len(objects) >= 32
    counts = {b: sum(o["colour_bin"] == b for o in objects) for b in COLOUR_BINS}
    assert min(counts.values()) >= 10
    yellow, table = hue_degrees(material_rgb("pikachu")), material_rgb("table")
    for obj in objects:
        for rgb in _colours(obj):
            hue = hue_distance(hue_degrees(rgb), yellow)
            if obj["colour_bin"] == "object_hue":
                assert hue <= 15.0 + 1e-6
            elif obj["colour_bin"] == "near_hue":
                assert 15.0 - 1e-6 <= hue <= 45.0 + 1e-6
            elif obj["colour_bin"] == "table":
                assert np.abs(np.subtract(rgb, table)).max() <= 0.08 + 1e-9
            else:
                assert hue >= 45.0 - 1e-6
    extents = [_extent(p) for o in objects for p in o["parts"]]
    assert 0.02 - 1e-9 <= min(extents) and max(extents) <= 0.13
    assert sum(e > 0.10 for e in extents) <= 0.1 * len(extents)  # only long capsules
    assert any("texture" in p for o in objects for p in o["parts"])
    assert len({p["type"] for o in objects for p in o["parts"]}) == 5
    # scenes: one bin each, all bins used, every object placed by some scene
    with benchmark.benchmark_task("throw") as task:
        scenes = [benchmark.benchmark_scene(task, s) for s in range(60)]
    by_name = {o["name"]: o["colour_bin"] for o in objects}
    for s in scenes:
        assert {by_name[n] for n, _ in s.distractors} == {benchmark.scene_bin(s)}
    assert {benchmark.scene_bin(s) for s in scenes} == set(COLOUR_BINS)


def test_robust_decoys_take_the_object_and_table_colours():
    config = DatasetConfig(variant="robust")
    assert config.decoy_fraction == 0.5
    assert config.decoy_bins == ("object_hue", "near_hue", "table")
    pool = robust_pool(config)
    yellow, table = hue_degrees(material_rgb("pikachu")), material_rgb("table")
    hue_like, near, table_like = pool[:32:3], pool[1:32:3], pool[2:32:3]  # bins in turn
    assert all(hue_distance(hue_degrees(c), yellow) <= 15 + 1e-6
               for o in hue_like for c in _colours(o))
    assert all(15 - 1e-6 <= hue_distance(hue_degrees(c), yellow) <= 45 + 1e-6
               for o in near for c in _colours(o))
    assert all(np.abs(np.subtract(c, table)).max() <= 0.08 + 1e-9
               for o in table_like for c in _colours(o))
    assert all(np.linalg.norm(np.subtract(c, material_rgb("pikachu"))) > 0.2
               for o in pool[32:] for c in _colours(o))  # the rest: no decoy colour
    # without decoys no pool colour comes near the object's (the earlier robust variant)
    plain = robust_pool(dataclasses.replace(config, decoy_fraction=0.0))
    assert all(np.linalg.norm(np.subtract(c, material_rgb("pikachu"))) > 0.2
               for o in plain for c in _colours(o))
