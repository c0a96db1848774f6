"""The paper's rows do not move when algorithms are added: tiny Table I and Table II with every
algorithm, run with two parallel jobs, against the same tables without the plus algorithms run
serially on this machine (any CPU), and, on the machine signature that stored them, against the
tables stored before the plus algorithms existed (tests/data/faithful_tiny/README.md)."""

import json
from pathlib import Path

import pandas as pd
import pytest

from dppt.experiments import reaching
from dppt.experiments import robot_tasks as rt
from dppt.reproduce import run_stage

STORED = Path(__file__).parent / "data" / "faithful_tiny"
CASES = [("reaching", "table1.csv"), ("reaching", "evaluation.csv"), ("reaching", "curves.csv"),
         ("robot_tasks", "table2.csv"), ("robot_tasks", "evaluation.csv"),
         ("robot_tasks", "curves.csv")]


def signature() -> dict[str, str]:
    """What fixes the float results of a tiny run here: torch's CPU kernels, the precision (the
    tests pin float32) and whether numpy dispatches to AVX-512 (its ``X86_V4`` targets, which
    ``$NPY_DISABLE_CPU_FEATURES`` turns off: in the reference's class, an AVX-512 CPU has the
    AVX2 signature and is held to the AVX2 rows, docs/replication.md)."""
    import torch

    from dppt.hardware import instruction_sets

    return {"torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "precision": "float32", "numpy_avx512f": instruction_sets()["numpy"] == "AVX512"}


def run(out: Path, cache: Path, jobs: int, plus: bool) -> Path:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(cache))
        mp.setenv("DPPT_PRECISION", "float32")  # the stored tables' precision, on any CPU
        reaching._behavior.cache_clear()
        rt.frozen_perception.cache_clear()
        run_stage("reaching", "tiny", out / "reaching", jobs=jobs, progress=False,
                  algorithms=["trpo", "vpg", "reps", "cem"] + (["trpo_replay", "more"] * plus),
                  variants=["faithful", "corrected"] + (["plus"] * plus))
        run_stage("robot_tasks", "tiny", out / "robot_tasks", jobs=jobs, progress=False,
                  parts=["table2"],
                  policy_searches=["trpo"] + (["trpo_replay", "more"] * plus))
        reaching._behavior.cache_clear()
        rt.frozen_perception.cache_clear()
    return out


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """Every algorithm, two jobs (make reproduce runs one per core)."""
    return run(tmp_path_factory.mktemp("out"), tmp_path_factory.mktemp("cache"), 2, True)


@pytest.fixture(scope="module")
def faithful_only(tmp_path_factory):
    """The faithful and corrected algorithms only, serially, in a cache of their own."""
    return run(tmp_path_factory.mktemp("out"), tmp_path_factory.mktemp("cache"), 1, False)


def faithful(path: Path) -> pd.DataFrame:
    """A table as text, without the plus rows and the column that only they need."""
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    if "policy_search" in frame:
        frame = frame[frame.policy_search == "trpo"].drop(columns="policy_search")
    if "variant" in frame:
        frame = frame[frame.variant != "plus"]
    if "distractors" in frame:  # the held-out benchmark's rows came later, beside them
        frame = frame[frame.distractors != "benchmark"]
    return frame.reset_index(drop=True)


@pytest.mark.parametrize("stage, name", CASES)
def test_faithful_rows_do_not_move_when_algorithms_are_added(outputs, faithful_only, stage,
                                                            name):
    alone = faithful(faithful_only / stage / name)
    assert len(alone) > 0
    pd.testing.assert_frame_equal(faithful(outputs / stage / name), alone, check_exact=True)


@pytest.mark.parametrize("stage, name", CASES)
def test_faithful_rows_are_bit_identical_to_the_stored_ones(outputs, stage, name):
    stored_on = json.loads((STORED / stage / "signature.json").read_text())
    if stored_on != signature():
        pytest.skip(f"stored on {stored_on}, this machine is {signature()}: float kernels "
                    "differ, so only the comparison regenerated here applies")
    stored = pd.read_csv(STORED / stage / name, dtype=str, keep_default_na=False)
    assert len(stored) > 0
    pd.testing.assert_frame_equal(faithful(outputs / stage / name), stored, check_exact=True)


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
