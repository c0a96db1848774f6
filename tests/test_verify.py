"""``dppt verify``: a reproduction against the reference, cell by cell; each rule can fail."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from dppt.analysis.verify import (
    OUTPUTS,
    VERIFICATION,
    Cell,
    allowed_difference,
    format_report,
    locate,
    reference_side,
    tolerance,
    verify,
)
from dppt.cli import main
from dppt.io import REPO_ROOT, file_digest
from dppt.reproduce.report import verify_reproduction

RESULTS = REPO_ROOT / "results"


@pytest.fixture(scope="module")
def committed_copy(tmp_path_factory) -> Path:
    """The committed results (tables, provenance, claims; no figures), copied once."""
    path = tmp_path_factory.mktemp("committed") / "results"
    shutil.copytree(RESULTS, path, ignore=shutil.ignore_patterns("*.png", "*.html"))
    return path


@pytest.fixture
def sides(tmp_path, committed_copy) -> tuple[Path, Path]:
    """A reference and a reproduction, each a copy of the committed results."""
    ref, rep = tmp_path / "reference" / "results", tmp_path / "reproduction" / "results"
    shutil.copytree(committed_copy, ref)
    shutil.copytree(committed_copy, rep)
    return ref, rep


def rewrite(results: Path, stage: str, name: str, frame: pd.DataFrame) -> None:
    """Write a table and record its new SHA-256 (and shape) in the stage's provenance, as a run
    that produced it would."""
    frame.to_csv(results / stage / name, index=False)
    prov_path = results / stage / "provenance.json"
    prov = json.loads(prov_path.read_text())
    prov["outputs"][name] = {"sha256": file_digest(results / stage / name), "rows": len(frame),
                             "columns": [str(c) for c in frame.columns]}
    prov_path.write_text(json.dumps(prov))


def check(ref: Path, rep: Path, **kw) -> tuple[dict, int]:
    """The record ``dppt verify REP --reference REF`` writes, and its exit status."""
    args = ["verify", str(rep), "--reference", str(ref)]
    args += [f"--{k.replace('_', '-')}={v}" for k, v in kw.items()]
    status = main(args)
    return json.loads((rep / VERIFICATION).read_text()), status


def test_identical_reproduction_agrees_everywhere(sides, capsys):
    ref, rep = sides
    record, status = check(ref, rep)
    printed = capsys.readouterr().out
    assert status == 0 and record["agrees"] and record["identical"]
    assert {"table1", "table2", "regimes", "efficiency", "perception", "behavior",
            "claims"} <= set(record["outputs"])
    for name, out in record["outputs"].items():
        assert out["total"] > 0 and out["agreed"] == out["total"], name
    assert record["outputs"]["table1"]["total"] == len(pd.read_csv(rep / "reaching/table1.csv"))
    # the robot map: one cell per (task, placement, attempts, max_kl), over its seeds
    robot = pd.read_csv(rep / "regimes/robot.csv")
    reaching = pd.read_csv(rep / "regimes/reaching.csv")
    cells = (robot.groupby(["task", "placement", "attempts", "max_kl"]).ngroups
             + reaching.groupby(["n_targets", "max_kl"]).ngroups * 2)
    assert record["outputs"]["regimes"]["total"] == cells
    assert "IDENTICAL" in printed and "byte-identical" in printed and "table1" in printed
    assert record["outcome"] == "identical"
    assert record["verdicts_changed"] == [] and record["same_machine"] is True


def test_the_record_has_the_documented_shape(sides):
    ref, rep = sides
    check(ref, rep)
    text = (rep / VERIFICATION).read_text()
    record = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert {"outputs", "verdicts_changed", "reference", "reproduction", "same_machine",
            "machine_differences", "protocol_differs", "altered", "agrees"} <= set(record)
    for out in record["outputs"].values():
        assert {"agreed", "total", "worst", "passes"} <= set(out)
        assert isinstance(out["agreed"], int) and isinstance(out["worst"], list)
    worst = record["outputs"]["table1"]["worst"][0]
    assert {"cell", "metric", "reference", "reproduction", "diff", "allowed", "agrees",
            "missing"} <= set(worst)
    assert set(worst["cell"]) == {"algorithm", "variant", "reward_type", "targets",
                                  "eval_reward"}
    stage = record["reproduction"]["stages"]["reaching"]
    made = json.loads((rep / "reaching/provenance.json").read_text())["hardware"]
    assert stage["hardware"] == made and made["precision"] in ("float32", "bf16")
    assert stage["machine"]
    assert isinstance(record["same_machine"], bool)


@pytest.mark.parametrize("factor, agrees", [(0.6, True), (1.4, False)])
def test_a_table1_cell_agrees_inside_the_combined_interval_only(sides, factor, agrees):
    ref, rep = sides
    table = pd.read_csv(rep / "reaching/table1.csv")
    half = (table.ci_high[0] - table.ci_low[0]) / 2
    allowed = math.hypot(half, half)  # both sides have the same interval here
    table.loc[0, "mean_reward"] += factor * allowed
    rewrite(rep, "reaching", "table1.csv", table)
    record, status = check(ref, rep)
    out = record["outputs"]["table1"]
    assert out["agreed"] == out["total"] - (not agrees)
    worst = out["worst"][0]
    assert worst["cell"]["algorithm"] == table.algorithm[0] and worst["agrees"] is agrees
    assert worst["allowed"] == pytest.approx(allowed)
    assert status == 0  # one cell of 80 is within the 90 % threshold ...
    _, strict = check(ref, rep, min_agreement=1.0)
    assert strict == (0 if agrees else 1)  # ... not of 100 %


def test_a_regime_cell_is_the_mean_over_its_seeds(sides):
    ref, rep = sides
    robot = pd.read_csv(rep / "regimes/robot.csv")
    cell = (robot.task == "grasp") & (robot.placement == "fixed") & (robot.attempts == 180) \
        & (robot.max_kl == 0.01)
    assert cell.sum() > 1
    robot.loc[cell, "mean_reward"] += 5.0  # every seed moved: the mean, not the spread
    rewrite(rep, "regimes", "robot.csv", robot)
    record, _ = check(ref, rep)
    worst = record["outputs"]["regimes"]["worst"][0]
    assert not worst["agrees"] and worst["diff"] == pytest.approx(5.0)
    assert worst["cell"] == {"map": "robot", "task": "grasp", "placement": "fixed",
                             "attempts": 180, "max_kl": 0.01}
    assert record["outputs"]["regimes"]["agreed"] == record["outputs"]["regimes"]["total"] - 1


def test_a_missing_cell_counts_as_disagreeing(sides):
    ref, rep = sides
    table = pd.read_csv(rep / "robot_tasks/table2.csv")
    rewrite(rep, "robot_tasks", "table2.csv", table.iloc[1:])
    record, _ = check(ref, rep)
    out = record["outputs"]["table2"]
    assert out["total"] == len(table) and out["agreed"] == len(table) - 1
    assert out["missing"] == 1 and out["worst"][0]["missing"] == "reproduction"
    assert out["worst"][0]["cell"]["task"] == table.task[0]


def test_a_changed_verdict_fails_and_is_listed(sides, capsys):
    ref, rep = sides
    claims = pd.read_csv(rep / "claims.csv", dtype=str, keep_default_na=False)
    before = claims.verdict[0]
    claims.loc[0, "verdict"] = "not reproduced" if before != "not reproduced" else "reproduced"
    claims.to_csv(rep / "claims.csv", index=False)
    record, status = check(ref, rep)
    assert status == 1 and not record["agrees"]
    assert record["verdicts_changed"] == [{"claim": claims.claim[0], "reference": before,
                                           "reproduction": claims.verdict[0]}]
    assert record["outputs"]["claims"]["agreed"] == record["outputs"]["claims"]["total"] - 1
    assert "Verdict changed" in capsys.readouterr().out


def test_an_output_below_the_threshold_fails(sides):
    ref, rep = sides
    table = pd.read_csv(rep / "perception/summary.csv")
    table["error_cm_none"] *= 3  # two of 26 cells
    table["error_cm_known"] *= 3
    table["error_cm_unknown"] += 5
    rewrite(rep, "perception", "summary.csv", table)
    record, status = check(ref, rep)
    out = record["outputs"]["perception"]
    assert out["agreed"] == out["total"] - 6 and not out["passes"] and status == 1


def test_an_altered_output_is_reported(sides):
    ref, rep = sides
    path = rep / "reaching/table1.csv"
    text = path.read_text()
    digit = next(i for i in range(len(text) - 1, 0, -1) if text[i].isdigit())
    path.write_text(text[:digit] + str((int(text[digit]) + 1) % 10) + text[digit + 1:])
    # the digest in the provenance is not updated
    record, status = check(ref, rep)
    assert status == 1 and any("reaching/table1.csv" in a for a in record["altered"])


def test_a_machine_difference_is_said_and_does_not_fail(sides, capsys):
    ref, rep = sides
    for stage in ("behavior", "perception", "reaching", "robot_tasks", "regimes"):
        path = ref / stage / "provenance.json"  # a reference written before the CPU fields
        prov = json.loads(path.read_text())
        for key in ("cpu_model", "cpu_capability", "bf16_native"):
            prov["machine"].pop(key, None)
        path.write_text(json.dumps(prov))
    made = json.loads((ref / "reaching/provenance.json").read_text())["hardware"]["precision"]
    other = "float32" if made == "bf16" else "bf16"  # whichever the committed results are not
    for stage in ("perception", "reaching"):
        path = rep / stage / "provenance.json"
        prov = json.loads(path.read_text())
        prov["hardware"]["precision"] = other
        prov["machine"] |= {"cpu_model": "Intel Xeon", "cpu_capability": "AVX512",
                            "bf16_native": True}
        path.write_text(json.dumps(prov))
    record, status = check(ref, rep)
    printed = capsys.readouterr().out
    assert status == 0 and record["same_machine"] is False
    assert record["machine_differences"]["reaching"]["precision"] == [made, other]
    assert "regenerated on another machine or precision" in printed
    assert "does not record cpu_model" in printed  # the old reference does not say
    assert "NOT A REPLICATION" not in printed
    assert set(record["machine_unknown"]) == {"behavior", "perception", "reaching", "robot_tasks",
                                              "regimes"}
    same, _ = check(ref, ref)
    assert same["same_machine"] and same["itself"]


def test_efficiency_uses_the_summary_intervals_where_it_has_them(sides):
    ref, rep = sides
    for side, shift in ((ref, 0.0), (rep, 0.02)):
        table = pd.read_csv(side / "robot_tasks/efficiency_summary.csv")
        table["at_180_ci_low"], table["at_180_ci_high"] = table.at_180 - 0.01, table.at_180 + 0.01
        table.loc[0, "at_180"] += shift  # beyond hypot(0.01, 0.01), not the seeds' interval
        rewrite(side, "robot_tasks", "efficiency_summary.csv", table)
    record, _ = check(ref, rep)
    worst = record["outputs"]["efficiency"]["worst"][0]
    assert (worst["cell"], worst["metric"], worst["agrees"]) == (
        {"task": table.task[0], "policy_search": table.policy_search[0]}, "at_180", False)
    assert worst["allowed"] == pytest.approx(math.hypot(0.01, 0.01), rel=1e-3)
    assert record["outputs"]["efficiency"]["agreed"] == record["outputs"]["efficiency"]["total"] - 1


def test_nan_on_both_sides_agrees_and_on_one_side_does_not():
    key = (("task", "grasp"), ("metric", "attempts_to_paper"))
    assert Cell(key, math.nan, math.nan, 60).agrees
    assert not Cell(key, math.nan, 540.0, 60).agrees
    assert not Cell(key, 480.0, math.nan, 60).agrees
    assert Cell(key, 480.0, 540.0, 60).agrees and not Cell(key, 480.0, 600.0, 60).agrees


def test_allowed_difference_combines_half_widths_in_quadrature():
    assert allowed_difference((0.4, 0.03), (0.5, 0.04), "mean_reward") == pytest.approx(0.05)
    # one seed on one side: the other side's interval for both
    assert allowed_difference((0.4, 0.03), (0.5, math.nan), "mean_reward") == pytest.approx(
        math.hypot(0.03, 0.03))
    assert allowed_difference((0.4, math.nan), (0.5, math.nan), "mean_reward") == \
        tolerance("mean_reward", 0.4)
    assert tolerance("error_cm_none", 10.0) == pytest.approx(2.5)  # relative
    assert tolerance("error_cm_none", 0.1) == pytest.approx(0.2)  # the absolute floor


def test_a_single_stage_run_compares_its_outputs_and_skips_the_rest(sides, tmp_path):
    ref, rep = sides
    run_dir = tmp_path / "runs" / "reaching" / "0123abcd"
    shutil.copytree(rep / "reaching", run_dir)
    reports = tmp_path / "runs" / "reports" / "quick-0123"
    reports.mkdir(parents=True)
    (reports / "provenance.json").write_text(json.dumps(
        {"stages": {"reaching": {"out": str(run_dir)}}}))
    side = locate(reports)
    assert side.stage_dirs == {"reaching": run_dir} and side.results is None
    record = verify(side, locate(ref))
    assert record["outputs"]["table1"]["agreed"] == record["outputs"]["table1"]["total"] > 0
    assert "skipped" in record["outputs"]["table2"] and "skipped" in record["outputs"]["claims"]
    assert record["agrees"]
    assert locate(run_dir).stage_dirs == {"reaching": run_dir}
    assert locate(ref.parent).results == ref  # a clone (or --out folder) holding results/


def test_nothing_to_compare_is_an_error(tmp_path, capsys):
    assert main(["verify", str(tmp_path), "--reference", str(tmp_path)]) == 2
    assert "no results" in capsys.readouterr().err
    assert not (tmp_path / VERIFICATION).exists()
    with pytest.raises(ValueError, match="min_agreement"):
        verify_reproduction(RESULTS, RESULTS, tmp_path / "v.json", min_agreement=1.5)


def test_the_stages_are_the_reproductions():
    from dppt.analysis.verify import STAGE_NAMES
    from dppt.reproduce.stages import STAGES

    assert STAGE_NAMES == tuple(STAGES)
    assert {stage for stage, *_ in OUTPUTS.values()} == set(STAGES)


def test_the_default_reference_is_results_committed_at_head():
    side = reference_side()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                          text=True).stdout.strip()
    assert side.rev == head and set(side.stages()) == {s for s, *_ in OUTPUTS.values()}
    committed = subprocess.run(["git", "show", "HEAD:results/claims.csv"], cwd=REPO_ROOT,
                               capture_output=True).stdout
    assert side.read(None, "claims.csv") == committed
    assert locate().results == RESULTS


def test_the_index_shows_the_verification(sides, tmp_path):
    from dppt.reproduce.report import write_index

    ref, rep = sides
    check(ref, rep)
    page = write_index(rep, tmp_path / "reports", runs=tmp_path / "runs").read_text()
    section = page[page.index("Verification against the reference"):]
    assert "<table" in section[:200] and "table1" in section and "<b>identical</b>" in section
    assert "computed in cpu/float32/AVX2, the reference in cpu/float32/AVX2" in section
    assert "earlier run" not in section
    prov = json.loads((rep / "reaching/provenance.json").read_text())
    prov["finished"] = "2099-01-01T00:00:00+0000"  # a newer run of the stage
    (rep / "reaching/provenance.json").write_text(json.dumps(prov))
    page = write_index(rep, tmp_path / "reports", runs=tmp_path / "runs").read_text()
    assert "verifies an earlier run" in page


def test_verify_refreshes_the_index_built_from_its_results(sides):
    ref, rep = sides
    reports = rep.parent / "reports"
    reports.mkdir()
    (reports / "index.html").write_text("<html>an index of before</html>")
    (reports / "provenance.json").write_text(json.dumps(
        {"profile": "paper", "stages": {s: {"out": f"results/{s}"} for s, *_ in
                                        OUTPUTS.values()}}))
    record, written = verify_reproduction(rep, ref)
    assert written == rep / VERIFICATION and record["agrees"]
    assert "Verification against the reference" in (reports / "index.html").read_text()


def test_format_report_names_the_worst_disagreeing_cell(sides):
    ref, rep = sides
    table = pd.read_csv(rep / "behavior/summary.csv")
    table.loc[0, "active_units"] += 3
    rewrite(rep, "behavior", "summary.csv", table)
    text = format_report(verify(locate(rep), locate(ref)))
    assert "Disagreeing cells" in text and "grasp active_units" in text


def test_another_protocol_is_compared_for_information_only(sides, capsys):
    ref, rep = sides
    path = rep / "robot_tasks" / "config.json"
    config = json.loads(path.read_text())
    config["protocol"]["seeds"] += 7
    path.write_text(json.dumps(config))
    table = pd.read_csv(rep / "robot_tasks/table2.csv")
    table["mean_reward"] += 1.0  # every cell moved
    rewrite(rep, "robot_tasks", "table2.csv", table)
    record, status = check(ref, rep)
    printed = capsys.readouterr().out
    assert not record["outputs"]["table2"]["passes"] and not record["agrees"]
    assert record["replication"] is False and "seeds" in record["protocol_differs"]["robot_tasks"]
    assert status == 0 and "NOT A REPLICATION" in printed


# ------------------------------------------------------------- another draw: the draw spread
def _another_class(results: Path, stages=("perception", "behavior", "robot_tasks")) -> None:
    """Make ``results``'s stages say they computed in another class (bf16 on AVX-512), as a
    native run on such a CPU records: its layers are other training draws."""
    for stage in stages:
        path = results / stage / "provenance.json"
        prov = json.loads(path.read_text())
        prov["hardware"] |= {"precision": "bf16", "compute": "cpu/bf16/AVX512"}
        path.write_text(json.dumps(prov))


def _paper_p90_unknown(results: Path) -> tuple[float, float, tuple[float, ...]]:
    """The reference's draws of the paper f_p's p90 unknown-distractor error: centre, the
    half-width for one new draw, the draws."""
    from dppt.stats import prediction_interval

    layers = pd.read_csv(results / "draws/layers.csv")
    draws = layers[layers.layer == "perception (paper)"].error_cm_p90_unknown.to_numpy(float)
    return (*prediction_interval(draws), tuple(draws))


def _set_p90_unknown(results: Path, value: float) -> None:
    table = pd.read_csv(results / "perception/summary.csv")
    table.loc[table.variant == "paper", "error_cm_p90_unknown"] = value
    rewrite(results, "perception", "summary.csv", table)


def _p90_cell(record: dict) -> dict:
    return next(c for c in record["outputs"]["perception"]["worst"]
                + record["outputs"]["perception"]["disagreeing"]
                if c["cell"] == {"variant": "paper"} and c["metric"] == "error_cm_p90_unknown")


def test_another_draw_inside_the_draw_spread_agrees_within_intervals(sides, capsys):
    ref, rep = sides
    centre, half, draws = _paper_p90_unknown(ref)
    _another_class(rep)
    inside = centre + 0.8 * half  # far beyond the fixed tolerance around the one draw
    _set_p90_unknown(rep, inside)
    reference = pd.read_csv(ref / "perception/summary.csv")
    assert abs(inside - reference.error_cm_p90_unknown[0]) > tolerance(
        "error_cm_p90_unknown", reference.error_cm_p90_unknown[0])
    record, status = check(ref, rep, min_agreement=0.5)
    cell = _p90_cell(record)
    assert cell["rule"] == "draws" and cell["agrees"] and cell["draws"] == list(draws)
    assert cell["centre"] == pytest.approx(centre) and cell["spread"] == pytest.approx(half)
    assert record["outcome"] == "agrees within intervals" and status == 0
    assert "perception" in record["draw_rule"]["stages"]
    assert record["compute_classes"]["perception"][1] == "cpu/bf16/AVX512"
    printed = capsys.readouterr().out
    assert "Computed in cpu/bf16/AVX512" in printed and "prediction interval" in printed


def test_another_draw_beyond_the_draw_spread_disagrees_and_is_named(sides, capsys):
    ref, rep = sides
    centre, half, _ = _paper_p90_unknown(ref)
    _another_class(rep)
    _set_p90_unknown(rep, centre + 1.5 * half)
    record, status = check(ref, rep, min_agreement=1.0)
    cell = _p90_cell(record)
    assert cell["rule"] == "draws" and not cell["agrees"]
    assert record["outcome"] == "disagrees" and status == 1
    printed = capsys.readouterr().out
    assert "paper error_cm_p90_unknown: reproduction" in printed
    assert "outside the reference's draw spread" in printed


def test_in_the_reference_class_a_new_value_is_judged_by_the_stated_tolerance(sides):
    ref, rep = sides
    centre, half, _ = _paper_p90_unknown(ref)
    _set_p90_unknown(rep, centre + 0.8 * half)  # inside the draw spread, but same class
    record, status = check(ref, rep, min_agreement=1.0)
    cell = _p90_cell(record)
    assert cell["rule"] == "interval" and not cell["agrees"] and status == 1
    assert record["draw_rule"]["stages"] == []


def test_expect_identical_fails_a_run_that_only_agrees_within_intervals(sides, capsys):
    ref, rep = sides
    record, status = check(ref, rep, expect="identical")
    assert record["outcome"] == "identical" and status == 0
    perception = pd.read_csv(rep / "perception/summary.csv")
    perception["train_seconds"] += 60.0  # another run's timings: not compared
    rewrite(rep, "perception", "summary.csv", perception)
    record, status = check(ref, rep, expect="identical")
    assert record["outcome"] == "identical" and not record["same_bytes"] and status == 0
    table = pd.read_csv(rep / "reaching/table1.csv")
    table.loc[0, "mean_reward"] += 1e-4  # inside every interval, no longer the same bytes
    rewrite(rep, "reaching", "table1.csv", table)
    record, status = check(ref, rep, expect="identical")
    assert record["outcome"] == "agrees within intervals" and record["agrees"] and status == 1
    assert "--expect identical" in capsys.readouterr().err
    assert check(ref, rep)[1] == 0


def test_another_draw_of_a_cell_without_draws_keeps_the_stated_tolerance_and_says_so(sides,
                                                                                     capsys):
    ref, rep = sides
    _another_class(rep)
    table = pd.read_csv(rep / "perception/summary.csv")
    table.loc[table.variant == "robust", "error_cm_none"] += 0.5  # the draws hold no robust f_p
    rewrite(rep, "perception", "summary.csv", table)
    record, _ = check(ref, rep)
    cell = record["outputs"]["perception"]["disagreeing"][0]
    assert (cell["cell"], cell["metric"]) == ({"variant": "robust"}, "error_cm_none")
    assert cell["rule"] == "interval, no draw spread" and cell["allowed"] == pytest.approx(
        tolerance("error_cm_none", pd.read_csv(ref / "perception/summary.csv").error_cm_none[1]))
    assert "the reference has no draws of this cell" in capsys.readouterr().out
