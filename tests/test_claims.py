"""The claims table: every verdict is a rule on measured numbers, each rule can fail."""

from __future__ import annotations

import itertools
from pathlib import Path

import pandas as pd
import pytest

from dppt.analysis.claims import (
    CLAIMS,
    COLUMNS,
    VERDICTS,
    claims,
    read_claims,
    results_root,
    write_claims,
)
from dppt.io import REPO_ROOT

TASKS = ("grasp", "throw")


# ---------------------------------------------------------------------------------- fixtures
def write(results: Path, stage: str, name: str, rows: list[dict]) -> None:
    (results / stage).mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(results / stage / name, index=False)


def curves(results: Path, area: dict[str, dict[str, float]], noise: float = 0.0) -> None:
    """``reaching/curves.csv`` whose faithful curves are flat at ``area[reward][algorithm]``,
    TRPO's ``± noise`` per trial (a corrected REPS above everything, which the rule must
    ignore)."""
    rows = [{"algorithm": algo, "variant": "faithful", "reward_type": reward, "trial": trial,
             "iteration": it,
             "mean_reward": value + (noise * (1 - 2 * trial) if algo == "trpo" else 0.0)}
            for reward, scores in area.items() for algo, value in scores.items()
            for trial, it in itertools.product(range(2), range(3))]
    rows += [{"algorithm": "reps", "variant": "corrected", "reward_type": r, "trial": 0,
              "iteration": 0, "mean_reward": 9.0} for r in area]
    write(results, "reaching", "curves.csv", rows)


def table1(results: Path, training: float = 0.41, novel: float = 0.37,
           flat: float | None = -1.05, half: float = 0.02) -> None:
    """``reaching/table1.csv`` (faithful TRPO, continuous, and the no_behavior variant) and its
    ``evaluation.csv``: three trials per row at ``value ± half``, the two variants' trial
    offsets opposite (their paired difference spreads by ``2 half`` per trial)."""
    trials = [{"algorithm": "trpo", "variant": variant, "reward_type": "continuous",
               "trial": trial, "targets": targets, "eval_reward": "continuous",
               "mean_reward": value + sign * offset}
              for variant, sign in (("faithful", 1), ("no_behavior", -1))
              for targets, value in (("training", training if variant == "faithful" else flat),
                                     ("novel", novel if variant == "faithful" else flat))
              if value is not None
              for trial, offset in enumerate((-half, 0.0, half))]
    write(results, "reaching", "evaluation.csv", trials)
    rows = []
    for variant, scores in (("faithful", {"training": training, "novel": novel}),
                            ("no_behavior", {"training": flat, "novel": flat})):
        for targets, value in scores.items():
            if value is None:
                continue
            paper = {"training": 0.57, "novel": 0.55}[targets] if variant == "faithful" else None
            rows.append({"algorithm": "trpo", "variant": variant, "reward_type": "continuous",
                         "targets": targets, "eval_reward": "continuous", "mean_reward": value,
                         "ci_low": value - half, "ci_high": value + half, "n_trials": 10,
                         "paper": paper})
            rows.append({**rows[-1], "eval_reward": "discrete", "mean_reward": 0.9,
                         "ci_low": 0.9, "ci_high": 0.9, "paper": None})
    write(results, "reaching", "table1.csv", rows)


def table2(results: Path, scores: dict[tuple, float], half: float = 0.05,
           regime_column: bool = True, noise: float = 0.0) -> None:
    """``robot_tasks/table2.csv`` from ``{(regime, task, distractors, trained_in): mean}``
    (paper perception), plus robust-perception rows the rules must ignore, and its
    ``evaluation.csv``: three seeds per cell, the cells without distractors trained on the
    robot exactly at the mean, the others ``± noise`` per seed (the paired differences spread
    by ``noise``)."""
    attempts = [{"regime": regime, "task": task, "seed": seed, "perception_variant": variant,
                 "trained_in": world, "policy_search": "trpo", "attempts": 180,
                 "distractors": distractors, "attempt": 0,
                 "reward": (value if variant == "paper" else 5.0)
                 + (0.0 if (distractors, world) == ("none", "robot") else noise * d),
                 "success": True}
                for (regime, task, distractors, world), value in scores.items()
                for variant in ("paper", "robust") for seed, d in enumerate((1.0, -1.0, 0.0))]
    write(results, "robot_tasks", "evaluation.csv", attempts)
    rows = []
    for (regime, task, distractors, world), value in scores.items():
        row = {"regime": regime, "task": task, "distractors": distractors,
               "perception_variant": "paper", "trained_in": world, "mean_reward": value,
               "std": 0.5, "ci_low": value - half, "ci_high": value + half,
               "success_rate": 0.5, "n_attempts": 36, "n_seeds": 3, "paper": None}
        rows += [row, {**row, "perception_variant": "robust", "mean_reward": 5.0,
                       "ci_low": 5.0, "ci_high": 5.0}]
    frame = pd.DataFrame(rows)
    if not regime_column:
        frame = frame.drop(columns="regime")
    (results / "robot_tasks").mkdir(parents=True, exist_ok=True)
    frame.to_csv(results / "robot_tasks" / "table2.csv", index=False)


def conditions(none: dict[str, float], known: dict[str, float] | None = None,
               unknown: dict[str, float] | None = None, regime: str = "whole_region",
               sim: dict[str, float] | None = None) -> dict[tuple, float]:
    """Table II scores of one regime: per task, none / known / unknown (robot-trained) and
    none (sim-trained)."""
    out = {}
    for task, value in none.items():
        out[(regime, task, "none", "robot")] = value
        out[(regime, task, "known", "robot")] = (known or none)[task]
        out[(regime, task, "unknown", "robot")] = (unknown or none)[task]
        if sim is not None:
            out[(regime, task, "none", "sim")] = sim[task]
    return out


def diagnosis(results: Path, ceiling: dict[str, float], sim_chosen: float = 9.0) -> None:
    rows = []
    for task, value in ceiling.items():
        rows.append({"task": task, "measure": "behaviour_ceiling", "seed": 0, "layer":
                     "behaviour", "detail": "best of 50 prior samples, chosen by robot "
                     "executions", "mean_reward": value, "success_rate": 0.5})
        rows.append({**rows[-1], "detail": "best of 50 prior samples, chosen by sim executions",
                     "mean_reward": sim_chosen})
        rows.append({**rows[-1], "measure": "oracle_trpo", "layer": "policy search",
                     "detail": "TRPO on the true object position", "mean_reward": sim_chosen})
    write(results, "robot_tasks", "diagnosis.csv", rows)


def robot_grid(results: Path, cells: dict[tuple, dict[str, float]]) -> None:
    """``regimes/robot.csv`` from ``{(placement, attempts, max_kl): {task: seed mean}}``
    (three seeds per cell, the mean and ±0.02 around it: a t half-width of 0.05)."""
    rows = [{"task": task, "placement": placement, "attempts": attempts, "max_kl": kl,
             "seed": seed, "mean_reward": value + d, "success_rate": 0.5}
            for (placement, attempts, kl), scores in cells.items()
            for task, value in scores.items() for seed, d in enumerate((-0.02, 0.0, 0.02))]
    write(results, "regimes", "robot.csv", rows)


def reaching_grid(results: Path, cells: dict[tuple, float]) -> None:
    rows = [{"n_targets": n, "max_kl": kl, "trial": trial, "novel_continuous": value + d,
             "training_continuous": value}
            for (n, kl), value in cells.items() for trial, d in enumerate((-0.01, 0.0, 0.01))]
    write(results, "regimes", "reaching.csv", rows)


def verdict(results: Path, index: int) -> pd.Series:
    return claims(results).iloc[index]


# ------------------------------------------------------------------------------------ shape
def test_no_results_measure_nothing(tmp_path):
    frame = claims(tmp_path)
    assert list(frame.columns) == list(COLUMNS)
    assert len(frame) == len(CLAIMS) == 7
    assert set(frame.verdict) == {"not measured"}
    assert (frame.regime.str.startswith("none measured")).all()


def test_committed_claims_are_the_committed_results():
    committed = REPO_ROOT / "results" / "claims.csv"
    if not committed.exists():
        pytest.skip("no results/claims.csv")
    ours = claims(REPO_ROOT / "results")
    pd.testing.assert_frame_equal(read_claims(REPO_ROOT / "results"), ours)
    assert set(ours.verdict) <= set(VERDICTS)
    for evidence in ours.evidence:
        for item in filter(None, evidence.split("; ")):
            assert (REPO_ROOT / item.partition("#")[0]).exists(), item


def test_write_claims_round_trips_and_evidence_is_relative(tmp_path):
    results = tmp_path / "results"
    table1(results)
    path = write_claims(results)
    assert path == results / "claims.csv"
    assert not list(results.glob(".claims*")), "written atomically, no temp file left"
    frame = read_claims(results)
    pd.testing.assert_frame_equal(frame, claims(results))
    row = frame.iloc[6]
    assert row.evidence.startswith("results/reaching/table1.csv#L")
    line = int(row.evidence.split("#L")[1].split("-")[0])
    text = (results / "reaching" / "table1.csv").read_text().splitlines()[line - 1]
    assert text.startswith("trpo,faithful,continuous,novel,continuous")


def test_results_root():
    assert results_root({"reaching": Path("r/reaching"), "robot_tasks": Path("r/robot_tasks")}
                        ) == Path("r")
    assert results_root({"reaching": Path("runs/reaching/ab12")}) is None
    assert results_root({"reaching": Path("a/reaching"), "behavior": Path("b/behavior")}) is None


# ------------------------------------------------------------------------------ claim rules
@pytest.mark.parametrize("area, expected", [
    ({"continuous": {"trpo": 0.3, "reps": 0.1, "vpg": 0.0, "cem": -1},
      "discrete": {"trpo": 0.2, "reps": 0.1, "vpg": 0.0, "cem": -1}}, "reproduced"),
    ({"continuous": {"trpo": 0.3, "reps": 0.1}, "discrete": {"trpo": 0.0, "reps": 0.1}},
     "in some regimes"),
    ({"continuous": {"trpo": 0.0, "reps": 0.1}, "discrete": {"trpo": 0.0, "vpg": 0.1}},
     "not reproduced"),
    ({"continuous": {"trpo": 0.3}}, "not measured"),
    ({"continuous": {"trpo": 0.12, "reps": 0.1}, "discrete": {"trpo": 0.12, "vpg": 0.1}},
     "inconclusive"),  # TRPO ahead by 0.02 ± 0.05 per trial: two trials decide nothing
])
def test_trpo_fastest(tmp_path, area, expected):
    curves(tmp_path, area, noise=0.05 if expected == "inconclusive" else 0.0)
    row = verdict(tmp_path, 0)
    assert row.verdict == expected
    if expected == "in some regimes":
        assert row.regime.startswith("reward continuous")


def test_table1_values(tmp_path):
    table1(tmp_path, training=0.55, novel=0.53)  # intervals above 0.57 - 0.05 and 0.55 - 0.05
    assert verdict(tmp_path, 1).verdict == "reproduced"
    table1(tmp_path, training=0.50, novel=0.47, half=0.1)  # intervals across the thresholds
    assert verdict(tmp_path, 1).verdict == "inconclusive"
    table1(tmp_path, training=0.57, novel=0.40)  # one target set fails: the claim fails
    row = verdict(tmp_path, 1)
    assert row.verdict == "not reproduced"
    assert "regime map and behaviour study not measured" in row.regime
    reaching_grid(tmp_path, {(1, 0.01): 0.45, (25, 0.05): 0.52})
    row = verdict(tmp_path, 1)
    assert row.verdict == "not reproduced" and "best: 25 training targets" in row.regime
    reaching_grid(tmp_path, {(1, 0.01): 0.60, (5, 0.05): 0.58, (25, 0.01): 0.40})
    row = verdict(tmp_path, 1)
    assert row.verdict == "in some regimes"
    assert row.regime.startswith("1 training targets, KL 0.01: novel 0.60")
    assert "2 of 3 cells" in row.regime
    assert f"{tmp_path.name}/regimes/reaching.csv" in row.evidence


def test_table1_counts_the_behaviour_study_as_regimes(tmp_path):
    """A behaviour model or reaching factor cell above 0.55 - 0.05 makes the claim hold in
    some regimes (today's VAE and the reference factor cell are Table I itself and do not
    count), and the study's strongest predictor is quoted beside it."""
    table1(tmp_path, training=0.57, novel=0.40)
    reaching_grid(tmp_path, {(25, 0.01): 0.40})
    scores = {"trpo_continuous": 0.40, "trpo_continuous_low": 0.38,
              "trpo_continuous_high": 0.42}
    write(tmp_path, "behavior_study", "models.csv", [
        {"model": "vae_z5_b0.05", **{k: v + 0.3 for k, v in scores.items()}},  # Table I's
        {"model": "vae_z2_b0.02", **scores}])
    write(tmp_path, "behavior_study", "factors_summary.csv", [
        {"region_area": 1.0, "init_std": 1.0, "novel_reward": 0.7, "ci_low": 0.6,
         "ci_high": 0.8},  # Table I's trials again
        {"region_area": 0.25, "init_std": 0.5, "novel_reward": 0.45, "ci_low": 0.40,
         "ci_high": 0.50}])
    write(tmp_path, "behavior_study", "correlations.csv", [
        {"search": "trpo", "measure": m, "n_models": 15, "spearman": rho, "ci_low": rho - 0.2,
         "ci_high": rho + 0.2, "excludes_zero_adjusted": adjusted}
        for m, rho, adjusted in (("recall_outcome", 0.3, False), ("zero_offset_cm", -0.7,
                                                                   True))])
    row = verdict(tmp_path, 1)
    assert row.verdict == "not reproduced"
    assert "none of 3 regime cells, behaviour models and reaching factors above 0.50" in \
        row.regime and "target region area 0.25, initial std 0.5" in row.regime
    assert "strongest predictor across 15 behaviour models: zero_offset_cm, Spearman -0.70 " \
        "[-0.90, -0.50] (survives Bonferroni over 2 measures)" in row.regime
    assert f"{tmp_path.name}/behavior_study/models.csv" in row.evidence
    write(tmp_path, "behavior_study", "models.csv", [
        {"model": "vae_z2_b0.02", **{k: v + 0.2 for k, v in scores.items()}}])
    row = verdict(tmp_path, 1)
    assert row.verdict == "in some regimes"
    assert row.regime.startswith("behaviour model vae_z2_b0.02: novel 0.60 [0.58, 0.62]")


def test_robot_tasks_learn(tmp_path):
    low = {"grasp": 0.4, "throw": -0.5}
    high = {"grasp": 1.2, "throw": 1.6}
    table2(tmp_path, conditions(high), regime_column=False)  # old file: all whole region
    assert verdict(tmp_path, 2).verdict == "reproduced"
    table2(tmp_path, conditions(low) | conditions(high, regime="paper"))
    assert verdict(tmp_path, 2).verdict == "in some regimes"
    assert verdict(tmp_path, 2).regime.startswith("paper placement")
    table2(tmp_path, conditions(low) | conditions({"grasp": 1.2, "throw": 0.9}, regime="paper"))
    row = verdict(tmp_path, 2)
    assert row.verdict == "not reproduced" and "regime map" not in row.regime
    robot_grid(tmp_path, {("fixed", 180, 0.05): high, ("pm3cm", 180, 0.01): high,
                          ("pm3cm", 180, 0.05): high, ("pm10cm", 180, 0.05): low,
                          ("whole_region", 720, 0.05): high})
    row = verdict(tmp_path, 2)
    assert row.verdict == "in some regimes"
    assert row.regime.startswith("placement ±3 cm, KL 0.01, 180 attempts"), row.regime
    robot_grid(tmp_path, {("fixed", 180, 0.05): {"grasp": 1.2, "throw": 0.8},
                          ("pm10cm", 720, 0.05): high, ("pm3cm", 360, 0.05): high})
    row = verdict(tmp_path, 2)
    assert row.verdict == "not reproduced"
    assert "only with more attempts: placement ±3 cm, KL 0.05, 360 attempts" in row.regime
    robot_grid(tmp_path, {("fixed", 180, 0.05): {"grasp": 1.03, "throw": 1.6}})  # [0.98, 1.08]
    assert verdict(tmp_path, 2).verdict == "not reproduced"
    table2(tmp_path, conditions({"grasp": 1.05, "throw": 1.6}), half=0.1)  # grasp [0.95, 1.15]
    row = verdict(tmp_path, 2)
    assert row.verdict == "inconclusive"
    assert row.regime.startswith("inconclusive (whole region, over 3 seeds: "
                                 "grasping 1.05 [0.95, 1.15]")


def draw_runs(results: Path, means: dict[tuple, list[float]], seeds: int = 4,
              spread: float = 0.02) -> None:
    """``draws/runs.csv``: per ``(regime, task, distractors)`` the faithful-TRPO runs of each
    draw at that draw's mean ``± spread`` over ``seeds`` seeds (a best plus search's rows at 9,
    which the rules must ignore)."""
    offsets = [spread * (1 - 2 * (s % 2)) for s in range(seeds)]
    write(results, "draws", "runs.csv", [
        {"draw": d, "task": task, "regime": regime, "policy_search": search,
         "distractors": distractors, "seed": s, "success_rate": 0.5,
         "mean_reward": (m + offsets[s]) if search == "trpo" else 9.0}
        for (regime, task, distractors), per_draw in means.items()
        for d, m in enumerate(per_draw) for s in range(seeds) for search in ("trpo", "more")])


def test_intervals_span_the_layer_draws(tmp_path):
    """Where the model-draw study ran a cell, the verdict rests on the interval over draws and
    seeds: three draws far apart make Table II's narrow seed interval inconclusive."""
    table2(tmp_path, conditions({"grasp": 1.2, "throw": 1.6}, known={"grasp": 1.2, "throw": 1.6}))
    assert verdict(tmp_path, 2).verdict == "reproduced"
    assert verdict(tmp_path, 3).verdict == "reproduced"
    apart, close = [0.6, 1.2, 1.8], [1.58, 1.6, 1.62]
    draw_runs(tmp_path, {("whole_region", "grasp", "none"): apart,
                         ("whole_region", "grasp", "known"): [m + 0.5 for m in apart],
                         ("whole_region", "throw", "none"): close,
                         ("whole_region", "throw", "known"): close})
    row = verdict(tmp_path, 2)
    assert row.verdict == "inconclusive", row.regime
    assert "over 3 draws × 4 seeds" in row.regime and "grasping 1.20 [" in row.regime
    assert "draws/runs.csv" in row.evidence
    row = verdict(tmp_path, 3)  # +0.5 on every draw and seed: fails the ±0.15 margin
    assert row.verdict == "in some regimes" and "grasping +0.50 [0.50, 0.50]" in row.regime
    # sim-trained policies have no draws: their interval stays the one over seeds
    table2(tmp_path, conditions({"grasp": 1.2, "throw": 1.6}, sim={"grasp": 1.2, "throw": 1.6}))
    assert "margin ±0.2, over 3 seeds" in verdict(tmp_path, 5).regime


def test_known_distractors(tmp_path):
    none = {"grasp": 1.0, "throw": 1.5}
    table2(tmp_path, conditions(none, known={"grasp": 0.9, "throw": 1.6}))
    assert verdict(tmp_path, 3).verdict == "reproduced"
    table2(tmp_path, conditions(none, known={"grasp": 0.9, "throw": 1.6})
           | conditions(none, known={"grasp": 0.5, "throw": 0.5}, regime="paper"))
    assert verdict(tmp_path, 3).verdict == "in some regimes"
    assert verdict(tmp_path, 3).regime.startswith("whole region grasping, whole region throwing")
    table2(tmp_path, conditions(none, known={"grasp": 0.5, "throw": 1.5}))
    assert verdict(tmp_path, 3).verdict == "in some regimes"  # throwing only
    table2(tmp_path, conditions(none, known={"grasp": 0.5, "throw": 1.0}))
    assert verdict(tmp_path, 3).verdict == "not reproduced"
    # -0.1 and +0.1 with a paired interval of ± 0.25: neither inside ±0.15 nor outside it
    table2(tmp_path, conditions(none, known={"grasp": 0.9, "throw": 1.6}), noise=0.1)
    row = verdict(tmp_path, 3)
    assert row.verdict == "inconclusive" and "-0.10 [-0.35, 0.15]" in row.regime
    # a mean inside the margin is not enough: the interval must lie inside it
    assert "+0.10 [-0.15, 0.35]" in row.regime


def test_unknown_distractors(tmp_path):
    none = {"grasp": 1.13, "throw": 1.58}
    table2(tmp_path, conditions(none, unknown={"grasp": 0.61, "throw": 0.83}))
    row = verdict(tmp_path, 4)
    assert row.verdict == "reproduced" and "-46%" in row.regime and "-47%" in row.regime
    table2(tmp_path, conditions(none, unknown={"grasp": 0.61, "throw": 0.83})
           | conditions(none, regime="paper"))
    assert verdict(tmp_path, 4).verdict == "in some regimes"
    table2(tmp_path, conditions(none, unknown={"grasp": 1.1, "throw": 0.83}))
    assert verdict(tmp_path, 4).verdict == "in some regimes"
    table2(tmp_path, conditions(none, unknown={"grasp": 1.0, "throw": 1.5}))
    assert verdict(tmp_path, 4).verdict == "not reproduced"
    table2(tmp_path, conditions({"grasp": 0.4, "throw": -0.5},
                                unknown={"grasp": 0.1, "throw": -0.9}))
    assert verdict(tmp_path, 4).verdict == "not measured"
    # a regime where only one task learned cannot support "both tasks"
    table2(tmp_path, conditions({"grasp": 1.13, "throw": 0.2},
                                unknown={"grasp": 0.5, "throw": 0.0}))
    assert verdict(tmp_path, 4).verdict == "in some regimes"


def test_sim_transfer(tmp_path):
    robot = {"grasp": 1.0, "throw": 1.5}
    table2(tmp_path, conditions(robot, sim={"grasp": 0.9, "throw": 1.4}))
    diagnosis(tmp_path, {"grasp": 1.4, "throw": 2.0})
    assert verdict(tmp_path, 5).verdict == "reproduced"
    diagnosis(tmp_path, {"grasp": 0.8, "throw": 2.0}, sim_chosen=5.0)  # sim-chosen ignored
    assert verdict(tmp_path, 5).verdict == "in some regimes"
    diagnosis(tmp_path, {"grasp": 0.8, "throw": 0.9})
    table2(tmp_path, conditions(robot, sim={"grasp": 0.5, "throw": 0.5}))
    assert verdict(tmp_path, 5).verdict == "not reproduced"
    (tmp_path / "robot_tasks" / "diagnosis.csv").unlink()
    table2(tmp_path, conditions(robot, sim={"grasp": 0.9, "throw": 1.4}))
    assert verdict(tmp_path, 5).verdict == "in some regimes", "half the claim measured"
    table2(tmp_path, conditions(robot))
    assert verdict(tmp_path, 5).verdict == "not measured"


def test_behaviour_layer(tmp_path):
    table1(tmp_path, novel=0.37, flat=-1.0)
    assert verdict(tmp_path, 6).verdict == "reproduced"
    table1(tmp_path, novel=0.37, flat=0.36)  # +0.01 ± 0.10 over three paired trials
    assert verdict(tmp_path, 6).verdict == "inconclusive"
    table1(tmp_path, novel=0.37, flat=0.6)
    assert verdict(tmp_path, 6).verdict == "not reproduced"
    table1(tmp_path, novel=0.37, flat=None)
    assert verdict(tmp_path, 6).verdict == "not measured"


# ------------------------------------------------------------------------- README and index
def test_readme_block_reads_claims_csv(tmp_path):
    from dppt.reproduce.readme import block

    results = tmp_path / "results"
    dirs = {s: results / s for s in ("reaching", "robot_tasks", "behavior", "perception")}
    table1(results)
    computed = block("claims", dirs)  # no claims.csv yet: computed from the results
    assert "[reaching/table1.csv#L4-L8](results/reaching/table1.csv#L4-L8)" in computed
    write_claims(results)
    assert block("claims", dirs) == computed
    frame = pd.read_csv(results / "claims.csv")
    frame.loc[0, "verdict"] = "reproduced"
    frame.to_csv(results / "claims.csv", index=False)
    assert block("claims", dirs) != computed


def test_index_opens_with_claims_and_regimes(tmp_path):
    from dppt.reproduce.report import write_index

    results, reports = tmp_path / "results", tmp_path / "reports"
    table1(results)
    write_claims(results)
    (results / "regimes").mkdir()
    for name in ("robot_heatmap.png", "reaching_heatmap.png"):
        (results / "regimes" / name).write_bytes(b"\x89PNG")
    (results / "regimes" / "reading.md").write_text(
        "# Reading\n\n- **grasping**: `pm3cm`\n  continues\n- throwing < 1\n\nA paragraph.\n")
    reports.mkdir()
    (reports / "regimes.html").write_text("<html></html>")
    page = write_index(results, reports, runs=tmp_path / "runs").read_text()
    claims_at = page.index('<table class="claims">')
    regimes_at = page.index("<h2>In which regime does the paper's claim hold?</h2>")
    assert claims_at < regimes_at < page.index("<h2>Table I")
    assert 'class="verdict reproduced"' in page and 'class="verdict not-measured"' in page
    assert 'href="../results/reaching/table1.csv#L' in page
    assert 'src="../results/regimes/robot_heatmap.png"' in page
    assert page.index("robot_heatmap.png") < page.index("reaching_heatmap.png")
    assert "<h3>Reading</h3>\n<ul>\n<li><strong>grasping</strong>: <code>pm3cm</code>\ncontinues" \
        "</li>\n<li>throwing &lt; 1</li>" in page and "<p>A paragraph.</p>" in page
    assert '<a href="regimes.html">' in page
    embedded = write_index(results, reports, embed_images=True, runs=tmp_path / "runs")
    assert "data:image/png;base64," in embedded.read_text()


def test_index_without_claims_or_regimes(tmp_path):
    from dppt.reproduce.report import write_index

    page = write_index(tmp_path / "results", tmp_path / "reports",
                       runs=tmp_path / "runs").read_text()
    assert "Claims table not available" in page
    assert "In which regime does the paper's claim hold?" in page
    assert "regime map not available" in page
    ablation = write_index({"reaching": tmp_path / "runs" / "reaching" / "ab12"},
                           tmp_path / "reports", runs=tmp_path / "runs").read_text()
    assert "Claims table not available" in ablation
