"""Observations rendered once (docs/design.md §8, *Render once*): the store gives what a fresh
render gives, bit for bit; every search and perception variant of a seed meets the same
scenes; a damaged entry is rebuilt; the store's key follows the render code only."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from dppt.experiments import observations as obs
from dppt.experiments import robot_tasks as rt
from dppt.network import perceive
from dppt.protocols import make_protocol
from dppt.sim.tasks import make_task
from dppt.threads import torch_threads


@pytest.fixture(scope="module")
def cache(robot_cache):
    return robot_cache


def fresh_states(batch: obs.Batch, variant: str = "paper") -> np.ndarray:
    """Today's observation path without the store: a new task, ``Task.observe``, ``f_p``."""
    task = (obs.benchmark.benchmark_task(batch.task, batch.placement)
            if batch.condition == obs.benchmark.FAMILY
            else make_task(batch.task, batch.world, placement=batch.placement))
    with task, torch_threads(1):
        images = np.stack([task.observe(s).image for s in obs.scenes(batch, task)])
        return perceive(rt.frozen_perception(variant, "tiny"), images)


def observer(variant: str = "paper", shared: bool = True) -> obs.Observer:
    return obs.Observer(rt.frozen_perception(variant, "tiny"),
                        obs.perception_key(variant, "tiny"), shared)


@pytest.mark.parametrize("world, placement, condition, renders", [
    ("robot", "pm3cm", "none", 3), ("sim", "pm3cm", "none", 3), ("robot", "pm3cm", "unknown", 3),
    ("robot", "pm3cm", "benchmark", 3),
    ("robot", "fixed", "none", 1)])  # one layout: rendered once, noised three times
def test_a_stored_observation_equals_a_fresh_render_bit_for_bit(cache, world, placement,
                                                                 condition, renders):
    batch = obs.Batch("grasp", world, placement, condition, (3, 17, 4242))
    first = observer()
    made = first.states(batch)
    assert first.renders == renders and obs.entry_path(batch, first.model).exists()
    again = observer()
    stored = again.states(batch)
    assert again.renders == 0  # read from the store
    want = fresh_states(batch)
    assert stored.shape == (3, 16) and stored.dtype == np.float64
    np.testing.assert_array_equal(stored, want)
    np.testing.assert_array_equal(made, want)


def test_fill_stores_what_a_run_would_compute(cache):
    batches = [obs.training_batch("throw", "robot", "whole_region", 5, i, 2) for i in range(2)]
    needs = obs.fill_needs([(b, (v, "tiny")) for b in batches for v in ("paper", "robust")])
    assert set(obs.missing(needs)) == set(batches)
    [job] = obs.plan_fill(obs.missing(needs), 10)
    result = obs.run_fill(job)
    assert result["renders"] == 4  # each scene rendered once for both perception variants
    obs.store_entries(result["entries"])
    assert obs.missing(needs) == {}
    for variant in ("paper", "robust"):
        reader = observer(variant)
        for b in batches:
            np.testing.assert_array_equal(reader.states(b), fresh_states(b, variant))
        assert reader.renders == 0


def test_training_scenes_come_from_their_own_stream():
    a = obs.training_batch("grasp", "robot", "pm3cm", 0, 3, 12)
    assert a == obs.training_batch("grasp", "robot", "pm3cm", 0, 3, 12)
    assert a.seeds == obs.training_batch("grasp", "sim", "pm3cm", 0, 3, 12).seeds  # paired
    others = [obs.training_batch("grasp", "robot", "pm3cm", 1, 3, 12),
              obs.training_batch("grasp", "robot", "pm3cm", 0, 4, 12),
              obs.training_batch("grasp", "robot", "fixed", 0, 3, 12),
              obs.training_batch("throw", "robot", "pm3cm", 0, 3, 12),
              obs.training_batch("grasp", "robot", "pm3cm", 0, 3, 12, condition="known")]
    assert all(not set(a.seeds) & set(b.seeds) for b in others)


def test_every_search_and_variant_of_a_seed_sees_the_same_scenes(cache):
    protocol = make_protocol("robot_tasks", "tiny", tasks=["grasp"], regimes=["paper"],
                             policy_searches=["trpo", "more"])
    configs = [c for c in rt.plan(protocol) if c.seed == 0]
    assert {(c.policy_search, c.perception_variant, c.trained_in) for c in configs} >= {
        ("trpo", "paper", "robot"), ("more", "paper", "robot"), ("trpo", "robust", "robot"),
        ("trpo", "paper", "sim")}
    seeds = {tuple(b.seeds for b in rt.batches(c)) for c in configs}
    assert len(seeds) == 1  # the same training and evaluation scenes, in the same order
    trpo, more = (next(c for c in configs if c.policy_search == s
                       and c.perception_variant == "paper" and c.trained_in == "robot")
                  for s in ("trpo", "more"))
    first = rt.run(trpo)
    second = rt.run(more)  # the same scenes: every observation comes from the store
    assert first.renders > 0 and second.renders == 0
    for frame in (first.evaluation, second.evaluation):
        assert frame.scene_seed.tolist() == first.evaluation.scene_seed.tolist()


def test_the_per_trial_path_gives_the_same_run(cache):
    protocol = make_protocol("robot_tasks", "tiny", tasks=["throw"], regimes=["paper"])
    config = replace(rt.plan(protocol)[0], eval_iterations=(1,), conditions=("none", "known"))
    shared, alone = rt.run(config), rt.run(config, shared=False)
    pd.testing.assert_frame_equal(shared.evaluation, alone.evaluation, check_exact=True)
    pd.testing.assert_frame_equal(shared.curves, alone.curves, check_exact=True)
    per_budget = 2 * config.n_eval * len(config.conditions)  # evaluated after 1 and 2 iterations
    assert alone.renders == config.n_iterations * config.n_attempts + per_budget
    assert rt.run(config).renders == 0


def test_a_truncated_entry_is_reported_with_its_path_and_rebuilt(cache):
    batch = obs.Batch("throw", "robot", "whole_region", "none", (11, 12))
    want = observer().states(batch)
    path = obs.entry_path(batch, obs.perception_key("paper", "tiny"))
    path.write_bytes(path.read_bytes()[:100])
    reader = observer()
    with pytest.warns(RuntimeWarning, match=rf"corrupt or truncated cache file {path}"):
        got = reader.states(batch)
    assert reader.renders == 2
    np.testing.assert_array_equal(got, want)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(observer().states(batch), want)  # rebuilt


def test_an_altered_entry_is_reported_with_its_path_and_rebuilt(cache):
    batch = obs.Batch("grasp", "robot", "whole_region", "none", (21, 22))
    want = observer().states(batch)
    path = obs.entry_path(batch, obs.perception_key("paper", "tiny"))
    data = bytearray(path.read_bytes())
    data[-8:] = bytes(8)  # the last state's last value, same size
    path.write_bytes(bytes(data))
    reader = observer()
    with pytest.warns(RuntimeWarning, match=rf"corrupt or truncated cache file {path}"):
        got = reader.states(batch)
    assert reader.renders == 2
    np.testing.assert_array_equal(got, want)


def test_usage_reports_the_store_on_disk(cache):
    used = obs.usage()
    files = list((cache / "observations").iterdir())
    assert used["entries"] == sum(f.suffix == ".npy" for f in files) > 0
    assert used["bytes"] == sum(f.stat().st_size for f in files)


def test_bench_counts_a_third_of_the_renders_or_fewer(cache):
    from dppt.bench import bench_robot_runs

    figures = bench_robot_runs("tiny", seeds=1)
    assert figures["robot_runs"] == 7  # 3 searches x 2 perceptions on the robot, 1 in sim
    assert figures["renders_per_robot_run"] <= figures[
        "renders_per_robot_run_per_trial_path"] / 3
    assert figures["renders_per_robot_run_warm"] == 0
    assert figures["observation_store_bytes_per_run"] > 0
