"""What varies between two honest runs (dppt.analysis.spread): draw spreads, seed spreads of
thresholded counts, and the draw rule's false alarms on the reference's own draws."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from dppt.analysis.spread import (
    MIN_DRAWS,
    binomial_half_width,
    compute_class_of,
    cross_class,
    crossing_half_width,
    draw_spreads,
    leave_one_draw_out,
)
from dppt.analysis.verify import locate
from dppt.io import REPO_ROOT
from dppt.stats import prediction_interval

KEY = (("variant", "paper"), ("metric", "error_cm_none"))


def test_the_prediction_interval_of_one_new_draw_widens_with_few_draws():
    values = np.array([1.0, 2.0, 3.0])
    centre, half = prediction_interval(values)
    from scipy.stats import t

    assert centre == 2.0 and half == pytest.approx(t.ppf(0.975, 2) * 1.0 * math.sqrt(1 + 1 / 3))
    assert prediction_interval(np.tile(values, 4))[1] < half  # more draws, a narrower interval


def test_the_committed_draws_give_a_spread_per_layer_metric_and_table2_cell():
    spreads = draw_spreads(locate(REPO_ROOT / "results"))
    layers = pd.read_csv(REPO_ROOT / "results/draws/layers.csv")
    paper = layers[layers.layer == "perception (paper)"]
    assert np.array_equal(spreads["perception"][KEY], paper.error_cm_none.to_numpy(float))
    per_draw = pd.read_csv(REPO_ROOT / "results/draws/per_draw.csv")
    assert len(spreads["table2"]) == per_draw.groupby(
        ["task", "regime", "policy_search", "distractors"]).ngroups
    table2 = pd.read_csv(REPO_ROOT / "results/robot_tasks/table2.csv")
    from dppt.analysis.cells import table2 as table2_cells

    cells = table2_cells(locate(REPO_ROOT / "results"))
    assert set(spreads["table2"]) <= set(cells)  # every draw cell is a Table II cell
    assert len(table2) > len(spreads["table2"])
    assert all(len(v) >= MIN_DRAWS for out in spreads.values() for v in out.values())


def test_leaving_one_draw_out_flags_a_draw_far_from_the_others():
    spreads = {"perception": {KEY: np.array([1.0, 1.1, 0.9, 1.05])}}
    assert leave_one_draw_out(spreads)["outside"] == 0
    spreads["perception"][KEY] = np.array([1.0, 1.1, 0.9, 9.0])
    alarms = leave_one_draw_out(spreads)
    assert alarms["checks"] == 4 and alarms["outside"] >= 1
    assert {c["draw"] for c in alarms["cells"]} >= {3} and alarms["expected"] == 0.05


def test_a_draw_of_another_class_is_judged_by_the_reference_interval():
    reference = {"perception": {KEY: np.array([1.0, 1.1, 0.9])}}
    near = {"perception": {KEY: np.array([1.05, 0.95])}}
    far = {"perception": {KEY: np.array([1.05, 5.0])}}
    assert cross_class(reference, near) == {"checks": 2, "outside": 0, "rate": 0.0}
    assert cross_class(reference, far) == {"checks": 2, "outside": 1, "rate": 0.5}


def test_the_binomial_half_width_is_wide_at_the_edges_too():
    assert binomial_half_width(0, 10) > 1.0  # 0 of 10 seeds is not a certainty
    assert binomial_half_width(5, 10) > binomial_half_width(0, 10)
    assert math.isnan(binomial_half_width(math.nan, 10))


def _curves(reach: list[int], budgets=(60, 120, 180)) -> pd.DataFrame:
    """Seeds whose curve steps from 0 to 2 at budget index ``reach[s]`` (never: len)."""
    return pd.DataFrame([{"seed": s, "attempts": b, "mean_reward": 2.0 * (i >= r)}
                         for s, r in enumerate(reach) for i, b in enumerate(budgets)])


def test_the_crossing_spread_is_zero_when_every_seed_crosses_together_and_grows_apart():
    same = _curves([1] * 8)
    assert crossing_half_width(same, 1.5, 240, per_seed=False) == 0
    assert crossing_half_width(same, 1.5, 240, per_seed=True) == 0
    apart = _curves([0, 0, 1, 1, 2, 2, 3, 3])  # two seeds never cross
    assert crossing_half_width(apart, 0.9, 240, per_seed=False) > 0
    assert crossing_half_width(apart, 0.9, 240, per_seed=True) > 0
    assert math.isnan(crossing_half_width(_curves([1]), 1.5, 240, per_seed=False))


def test_the_compute_class_of_a_stage_is_read_from_its_provenance():
    assert compute_class_of({"hardware": {"compute": "cpu/bf16/AVX512"}}) == "cpu/bf16/AVX512"
    old = {"hardware": {"device": "cpu", "precision": "float32"},
           "machine": {"cpu_capability": "AVX2"}}  # written before the class was
    assert compute_class_of(old) == "cpu/float32/AVX2"
    assert compute_class_of({"hardware": {"device": "cpu"}}) is None
    assert compute_class_of(None) is None
