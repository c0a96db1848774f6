"""Agreement with the paper (dppt.analysis.agreement): the prediction interval of one run of the
paper's protocol, its coverage, the cells of Tables I and II, and ``dppt verify --reference
paper``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import t

from dppt.analysis.agreement import (
    FILE,
    agreement_counts,
    paper_agreement,
    protocol_prediction,
    summary_table,
    verify_paper,
    write_paper_agreement,
)
from dppt.experiments.reaching import PAPER_TABLE1
from dppt.experiments.robot_tasks import PAPER_TABLE2
from dppt.protocols import PAPER_ALGORITHMS


def test_with_one_draw_it_is_the_seeds_only_interval_of_an_m_trial_mean():
    values = np.array([0.1, 0.3, 0.2, 0.5, 0.4, 0.35, 0.25, 0.15, 0.45, 0.3])
    p = protocol_prediction(values, m=3)
    half = t.ppf(0.975, 9) * values.std(ddof=1) * math.sqrt(1 / 3 + 1 / 10)
    assert p.centre == pytest.approx(values.mean())
    assert (p.low, p.high) == pytest.approx((values.mean() - half, values.mean() + half))
    assert (p.draws, p.runs, p.df) == (1, 10, 9.0)
    # one run is predicted less precisely than a mean of three
    assert protocol_prediction(values, m=1).high > p.high
    with pytest.raises(ValueError, match="2 seeds"):
        protocol_prediction(np.array([[1.0], [2.0]]), m=1)
    with pytest.raises(ValueError):
        protocol_prediction(np.array([[1.0, np.nan], [2.0, 3.0]]), m=1)


@pytest.mark.parametrize("sd_draw", [0.0, 0.5, 1.5])
def test_the_interval_covers_a_new_draws_run_about_95_times_in_100(sd_draw):
    """Simulate the crossed model y = mu + a_d + b_s + e; the paper's run is one new draw with m
    new seeds. The coverage must be near 95 %, neither the seeds-only interval's
    undercoverage when draws vary nor far above it."""
    rng = np.random.default_rng(0)
    n_d, n_s, m, sd_seed, sd_e, sims = 3, 10, 1, 0.3, 0.4, 3000
    hits = 0
    for _ in range(sims):
        y = (rng.normal(0, sd_draw, (n_d, 1)) + rng.normal(0, sd_seed, (1, n_s))
             + rng.normal(0, sd_e, (n_d, n_s)))
        new = rng.normal(0, sd_draw) + rng.normal(0, math.hypot(sd_seed, sd_e), m).mean()
        hits += protocol_prediction(y, m).holds(new)
    assert 0.92 <= hits / sims <= 0.99


def test_draws_widen_the_interval_where_they_differ():
    rng = np.random.default_rng(1)
    seeds = rng.normal(0, 0.1, (1, 10))
    same = seeds + rng.normal(0, 0.05, (3, 10))
    apart = same + np.array([[-1.0], [0.0], [1.0]])
    assert protocol_prediction(apart, 1).high - protocol_prediction(apart, 1).low > \
        3 * (protocol_prediction(same, 1).high - protocol_prediction(same, 1).low)


class FakeSide:
    """A side whose tables are given (stage, file) -> frame."""

    def __init__(self, tables: dict[tuple[str, str], pd.DataFrame]):
        self.tables = tables

    def table(self, stage: str, name: str) -> pd.DataFrame | None:
        return self.tables.get((stage, name))


def reaching_runs(rng: np.random.Generator, shift: dict[str, float]) -> pd.DataFrame:
    """Ten trials per faithful Table I cell around the paper's value plus ``shift[algorithm]``."""
    rows = []
    for algorithm in PAPER_ALGORITHMS:
        for i, (targets, reward) in enumerate([("training", "continuous"),
                                                ("training", "discrete"),
                                                ("novel", "continuous"), ("novel", "discrete")]):
            for trial in range(10):
                rows.append({"algorithm": algorithm, "variant": "faithful", "reward_type": reward,
                             "trial": trial, "targets": targets, "eval_reward": reward,
                             "mean_reward": PAPER_TABLE1[algorithm][i] + shift.get(algorithm, 0)
                             + rng.normal(0, 0.05)})
    return pd.DataFrame(rows)


def robot_runs(rng: np.random.Generator, level: dict[str, float]) -> pd.DataFrame:
    """The draws stage's runs: 3 draws x 10 seeds per task, regime and condition."""
    rows = []
    for regime in ("whole_region", "paper"):
        for task in ("grasp", "throw"):
            for draw in range(3):
                for seed in range(10):
                    base = level[regime] + rng.normal(0, 0.1)
                    for c, cost in (("none", 0.0), ("known", 0.0), ("unknown", 0.1),
                                    ("benchmark", 0.2)):
                        rows.append({"draw": draw, "task": task, "regime": regime,
                                     "policy_search": "trpo", "distractors": c, "seed": seed,
                                     "mean_reward": base - cost + (c != "none")
                                     * rng.normal(0, 0.03), "success_rate": 0.5})
    return pd.DataFrame(rows)


def test_table1_cells_agree_near_the_paper_and_are_off_far_from_it():
    rng = np.random.default_rng(2)
    side = FakeSide({("reaching", "evaluation.csv"): reaching_runs(rng, {"reps": -0.5})})
    cells = paper_agreement(side)
    table1 = cells[cells.table == "Table I"]
    assert len(table1) == 16 and (table1.draws == 1).all() and (table1.runs == 10).all()
    assert table1[table1.row == "REPS"].agrees.eq(False).all()
    assert table1[table1.row != "REPS"].agrees.eq(True).all()
    reps = table1[table1.row == "REPS"]
    assert (reps.off_by > 0.3).all()  # the paper lies above our interval
    counts = agreement_counts(cells).set_index("table").loc["Table I"]
    assert (counts.agree, counts.tested, counts.cells) == (12, 16, 16)
    assert summary_table(cells).loc["Table I", "off the paper"] == "REPS: all"


def test_trpo_takes_the_behaviour_studys_draws_of_table1s_vae():
    rng = np.random.default_rng(3)
    reaching = reaching_runs(rng, {})
    study = []
    for d in (1, 2):
        frame = reaching[reaching.algorithm == "trpo"].copy()
        frame["mean_reward"] += 0.3 * d
        study.append(frame.assign(model=f"vae_z5_b0.05_draw{d}"))
    other = reaching[reaching.algorithm == "trpo"].assign(model="vae_z2_b0.02")  # not a draw
    other["mean_reward"] += 5.0
    side = FakeSide({("reaching", "evaluation.csv"): reaching,
                     ("behavior_study", "evaluation.csv"): pd.concat([*study, other])})
    cells = paper_agreement(side)
    trpo = cells[(cells.table == "Table I") & (cells.row == "TRPO")]
    assert (trpo.draws == 3).all()
    assert trpo.ours.to_numpy() == pytest.approx(np.array(PAPER_TABLE1["trpo"]) + 0.3, abs=0.05)
    assert (cells[(cells.table == "Table I") & (cells.row == "VPG")].draws == 1).all()


def test_table2_and_distractor_costs_per_regime_untested_where_the_task_did_not_learn():
    rng = np.random.default_rng(4)
    side = FakeSide({("draws", "runs.csv"): robot_runs(rng, {"whole_region": 0.3,
                                                            "paper": 1.4})})
    cells = paper_agreement(side)
    table2 = cells[cells.table == "Table II"]
    assert len(table2) == 12 and (table2.draws == 3).all()
    whole = table2[table2.regime == "whole region"]
    assert whole.agrees.eq(False).all()  # 0.3 where the paper has 0.61 to 1.58
    costs = cells[cells.table == "distractor cost"]
    assert costs[costs.regime == "whole region"].agrees.isna().all()  # none = 0.3 <= 0.5
    paper = costs[costs.regime == "paper placement"].set_index(["row", "column"])
    assert paper.loc[("grasping", "known"), "agrees"]  # 0 % against the paper's -2 %
    # a 0.1 drop of 1.4 is -7 %, and the paired spread small: the paper's -46 % is off
    assert paper.loc[("grasping", "unknown"), "ours"] == pytest.approx(-0.1 / 1.4, abs=0.02)
    assert not paper.loc[("grasping", "unknown"), "agrees"]
    assert paper.loc[("grasping", "unknown"), "paper"] == pytest.approx(
        PAPER_TABLE2["grasp"][2] / PAPER_TABLE2["grasp"][0] - 1)
    assert summary_table(cells).loc["distractor cost, whole region",
                                    "agrees with the paper"] == "0 of 0 (4 not tested)"


def test_without_the_draws_stage_table2_reads_the_robot_tasks_seeds():
    rows = [{"regime": "paper", "task": task, "seed": seed, "perception_variant": "paper",
             "trained_in": "robot", "policy_search": "trpo", "attempts": 180,
             "distractors": c, "attempt": a, "reward": 1.0 + 0.1 * ((seed + a) % 3)}
            for task in ("grasp", "throw") for seed in range(4)
            for c in ("none", "known", "unknown") for a in range(12)]
    side = FakeSide({("robot_tasks", "evaluation.csv"): pd.DataFrame(rows)})
    table2 = paper_agreement(side).query("table == 'Table II'")
    assert len(table2) == 6 and (table2.draws == 1).all() and (table2.runs == 4).all()


def write_stage(root: Path, stage: str, files: dict[str, pd.DataFrame]) -> None:
    folder = root / stage
    folder.mkdir(parents=True)
    (folder / "provenance.json").write_text(json.dumps({"stage": stage}))
    for name, frame in files.items():
        frame.to_csv(folder / name, index=False)


def test_verify_reference_paper_writes_the_cells_beside_the_results(tmp_path, capsys):
    from dppt.cli import main

    rng = np.random.default_rng(5)
    results = tmp_path / "results"
    write_stage(results, "reaching", {"evaluation.csv": reaching_runs(rng, {"cem": 2.0})})
    write_stage(results, "draws", {"runs.csv": robot_runs(rng, {"whole_region": 1.0,
                                                                "paper": 1.2})})
    assert main(["verify", str(results), "--reference", "paper"]) == 0
    out = capsys.readouterr().out
    assert "Table I: agrees with the paper in 12 of 16 cells" in out
    assert "off    Table I: CEM" in out
    written = pd.read_csv(results / FILE)
    assert len(written) == 16 + 12 + 8
    # the same cells as dppt reproduce writes beside claims.csv
    again = pd.read_csv(write_paper_agreement(results))
    pd.testing.assert_frame_equal(written, again)
    cells, path = verify_paper(results, tmp_path / "elsewhere.csv")
    assert path == tmp_path / "elsewhere.csv" and path.is_file() and len(cells) == 36
