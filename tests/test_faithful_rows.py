"""The paper's rows do not move when algorithms are added: tiny Table I and Table II (and their
per-trial files) against the tables stored before the plus algorithms existed
(tests/data/faithful_tiny/README.md), run here with two parallel jobs against tables made
serially."""

from pathlib import Path

import pandas as pd
import pytest

from dppt.experiments import reaching
from dppt.experiments import robot_tasks as rt
from dppt.reproduce import run_stage

STORED = Path(__file__).parent / "data" / "faithful_tiny"


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    cache, out = tmp_path_factory.mktemp("cache"), tmp_path_factory.mktemp("out")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(cache))
        mp.setenv("DPPT_PRECISION", "float32")  # the stored tables' precision, on any CPU
        reaching._behavior.cache_clear()
        rt.frozen_perception.cache_clear()
        # two jobs (make reproduce runs one per core); the stored tables were made serially
        run_stage("reaching", "tiny", out / "reaching", jobs=2, progress=False,
                  algorithms=["trpo", "vpg", "reps", "cem", "trpo_replay", "more"],
                  variants=["faithful", "corrected", "plus"])
        run_stage("robot_tasks", "tiny", out / "robot_tasks", jobs=2, progress=False,
                  parts=["table2"])
        reaching._behavior.cache_clear()
        rt.frozen_perception.cache_clear()
    return out


def faithful(path: Path) -> pd.DataFrame:
    """Today's file as text, without the plus rows and the column that only they need."""
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    if "policy_search" in frame:
        frame = frame[frame.policy_search == "trpo"].drop(columns="policy_search")
    if "variant" in frame:
        frame = frame[frame.variant != "plus"]
    if "distractors" in frame:  # the held-out benchmark's rows came later, beside them
        frame = frame[frame.distractors != "benchmark"]
    return frame.reset_index(drop=True)


@pytest.mark.parametrize("stage, name", [
    ("reaching", "table1.csv"), ("reaching", "evaluation.csv"), ("reaching", "curves.csv"),
    ("robot_tasks", "table2.csv"), ("robot_tasks", "evaluation.csv"),
    ("robot_tasks", "curves.csv")])
def test_faithful_rows_are_bit_identical_to_the_stored_ones(outputs, stage, name):
    stored = pd.read_csv(STORED / stage / name, dtype=str, keep_default_na=False)
    today = faithful(outputs / stage / name)
    assert len(stored) > 0
    pd.testing.assert_frame_equal(today, stored, check_exact=True)


def test_the_plus_rows_are_there_beside_them(outputs):
    table1 = pd.read_csv(outputs / "reaching" / "table1.csv")
    plus = table1[table1.variant == "plus"]
    assert set(plus.algorithm) == {"trpo_replay", "more"} and plus.paper.isna().all()
    table2 = pd.read_csv(outputs / "robot_tasks" / "table2.csv")
    for search in ("trpo_replay", "more"):
        rows = table2[table2.policy_search == search]
        # both regimes, both tasks, every distractor condition (benchmark too), both
        # perceptions, robot-trained
        assert len(rows) == 2 * 2 * 4 * 2 and set(rows.trained_in) == {"robot"}
        assert rows.paper.isna().all()
