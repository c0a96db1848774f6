"""The paper's claims (Sec. IV), each with a verdict computed from the measured results
(docs/design.md §8, *Claims table*; §11).

:func:`claims` reads the stage outputs under a results folder (``reaching/``, ``robot_tasks/``,
``regimes/``, ``draws/``) and returns one row per claim, in the paper's order, with the columns
``claim`` (a few words), ``verdict`` (``reproduced``, ``in some regimes``, ``inconclusive``,
``not reproduced``, or ``not measured`` when its files are missing), ``regime`` (where it holds,
with the numbers and 95 % intervals the verdict rests on) and ``evidence`` (the files and
``#L<line>`` rows that show it, ``; ``-separated, relative to the folder above ``results``).

Each verdict is a fixed rule on the measured intervals, documented in the function that applies
it (``claim_*``): a part of a claim *holds* when its 95 % t interval supports the paper's
statement, *fails* when it excludes it, and is *inconclusive* otherwise; :func:`_verdict`
combines the parts. Where the model-draw study ran a Table II cell, its interval spans the
layers' training draws as well as the seeds (:func:`_over_draws`). :func:`write_claims` writes
``<results>/claims.csv``. The claims are in :mod:`~dppt.analysis.claims_reaching` and
:mod:`~dppt.analysis.claims_robot`, what they share in :mod:`~dppt.analysis.evidence`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import pandas as pd

from dppt.analysis.claims_reaching import (
    claim_behaviour_layer,
    claim_table1_trpo,
    claim_trpo_fastest,
)
from dppt.analysis.claims_robot import (
    claim_known_distractors,
    claim_robot_learns,
    claim_sim_transfer,
    claim_unknown_distractors,
)
from dppt.analysis.evidence import (
    COLUMNS,
    PLACEMENT_NAMES,
    TASK_LABELS,
    UNKNOWN_MIN_NONE,
    VERDICTS,
    Sources,
)
from dppt.io import write_csv

#: the claims, in the paper's order
CLAIMS: tuple[Callable[[Sources], dict[str, str]], ...] = (
    claim_trpo_fastest, claim_table1_trpo, claim_robot_learns, claim_known_distractors,
    claim_unknown_distractors, claim_sim_transfer, claim_behaviour_layer)


def results_root(stage_dirs: Mapping[str, Path]) -> Path | None:
    """The folder holding the stage folders (``<results>/<stage>``), or None when they do not
    share one (e.g. ablation runs under ``runs/<stage>/<hash>/``)."""
    parents = {Path(d).parent for s, d in stage_dirs.items() if Path(d).name == s}
    if len(parents) != 1 or any(Path(d).name != s for s, d in stage_dirs.items()):
        return None
    return parents.pop()


def claims(results: Path, stage_dirs: Mapping[str, Path] | None = None) -> pd.DataFrame:
    """The claims table from the result files under ``results`` (``reaching/``,
    ``robot_tasks/``, ``regimes/``; ``stage_dirs`` overrides a stage's folder)."""
    src = Sources(Path(results), {k: Path(v) for k, v in (stage_dirs or {}).items()})
    return pd.DataFrame([claim(src) for claim in CLAIMS], columns=list(COLUMNS))


def write_claims(results: Path, stage_dirs: Mapping[str, Path] | None = None) -> Path:
    """Write :func:`claims` to ``<results>/claims.csv`` (atomically); its path."""
    return write_csv(Path(results) / "claims.csv", claims(results, stage_dirs))


def read_claims(results: Path, stage_dirs: Mapping[str, Path] | None = None) -> pd.DataFrame:
    """``<results>/claims.csv``, or the table computed from the results when it is missing."""
    path = Path(results) / "claims.csv"
    if path.exists():
        return pd.read_csv(path, dtype=str, keep_default_na=False)
    return claims(results, stage_dirs)


__all__ = ["CLAIMS", "COLUMNS", "PLACEMENT_NAMES", "TASK_LABELS", "UNKNOWN_MIN_NONE", "VERDICTS",
           "claims", "read_claims", "results_root", "write_claims"]
