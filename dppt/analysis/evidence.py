"""What the claims share (docs/design.md §8, *Claims table*): the result files they read
(:class:`Sources`), the rules that turn a 95 % interval into *holds*, *fails* or *inconclusive*
and the parts into a verdict (:func:`_verdict`), the thresholds the rules use, and Table II's
cells over seeds and, where the model-draw study ran them, over the layers' training draws
(:func:`_over_draws`). The claims themselves are in :mod:`~dppt.analysis.claims_reaching` and
:mod:`~dppt.analysis.claims_robot`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dppt.analysis.records import read_json
from dppt.stats import crossed_components, t_interval

VERDICTS = ("reproduced", "in some regimes", "inconclusive", "not reproduced", "not measured")

COLUMNS = ("claim", "verdict", "regime", "evidence")

#: the paper's Table I values for faithful TRPO, continuous reward (used where the table has none)
PAPER_TABLE1 = {"training": 0.57, "novel": 0.55}

TABLE1_TOLERANCE = 0.05  #: |ours - paper| that counts as reaching the paper's value

STUDY_REFERENCE = "vae_z5_b0.05"  #: the behaviour study's name of today's VAE (Table I's own)

SUCCESS_REWARD = 1.0  #: Table II's "learned": mean reward above 1 (a success is 1 or more)

KNOWN_TOLERANCE = 0.15  #: |known - none| that counts as "costs nothing"

UNKNOWN_MIN_NONE = 0.5  #: a drop is measured only where the task learned (none above this)

UNKNOWN_MIN_DROP = 0.25  #: relative drop that counts as "drastic" (paper: 0.47 and 0.46)

TRANSFER_TOLERANCE = 0.2  #: |sim-trained - robot-trained| that counts as transferring

#: the regime map's object placements, narrowest first
PLACEMENT_NAMES = {"fixed": "fixed position", "pm3cm": "±3 cm", "pm10cm": "±10 cm",
                   "whole_region": "whole region"}

TASK_LABELS = {"grasp": "grasping", "throw": "throwing"}


@dataclass(frozen=True)
class Sources:
    """Where the result files are: ``<results>/<stage>/`` unless ``stage_dirs`` says else."""

    results: Path
    stage_dirs: Mapping[str, Path]
    #: the tables read so far (each file is read once; the rules filter, never alter, them)
    _tables: dict[Path, pd.DataFrame | None] = field(default_factory=dict, compare=False,
                                                      repr=False)

    def path(self, stage: str, name: str) -> Path:
        return Path(self.stage_dirs.get(stage, self.results / stage)) / name

    def read(self, stage: str, name: str) -> pd.DataFrame | None:
        path = self.path(stage, name)
        if path not in self._tables:
            self._tables[path] = pd.read_csv(path) if path.exists() else None
        return self._tables[path]

    def config(self, stage: str) -> dict:
        return (read_json(self.path(stage, "config.json")) or {}).get("protocol", {})

    def evidence(self, stage: str, name: str, rows: Iterable[int] = ()) -> str:
        """``stage/name`` relative to the folder above ``results``, with a line anchor for
        ``rows`` (DataFrame index labels of a CSV read whole: line = label + 2)."""
        link = Path(os.path.relpath(self.path(stage, name).resolve(),
                                    self.results.resolve().parent)).as_posix()
        lines = sorted(int(r) + 2 for r in rows)
        if lines:
            link += f"#L{lines[0]}" + (f"-L{lines[-1]}" if lines[-1] != lines[0] else "")
        return link


def _row(claim: str, verdict: str, regime: str, evidence: Iterable[str]) -> dict[str, str]:
    assert verdict in VERDICTS, verdict
    return {"claim": claim, "verdict": verdict, "regime": regime,
            "evidence": "; ".join(dict.fromkeys(e for e in evidence if e))}


def _n(value: float) -> str:
    return f"{value:.2f}"


def _signed(value: float) -> str:
    return f"{value:+.2f}"


def _ci(low: float, high: float) -> str:
    return f"[{_n(low)}, {_n(high)}]"


def _above(low: float, high: float, threshold: float) -> str:
    """``holds`` if the interval lies above ``threshold``, ``fails`` if below, else
    ``inconclusive``."""
    return "holds" if low > threshold else "fails" if high < threshold else "inconclusive"


def _within(low: float, high: float, margin: float) -> str:
    """Equivalence: ``holds`` if the interval lies inside ``[-margin, margin]``, ``fails`` if
    entirely outside it, else ``inconclusive``."""
    if -margin <= low and high <= margin:
        return "holds"
    return "fails" if high < -margin or low > margin else "inconclusive"


def _interval_or_point(values: pd.Series) -> tuple[float, float]:
    """The t interval of ``values``, or ``(v, v)`` for a single value (no spread measured)."""
    return (float(values.iloc[0]),) * 2 if len(values) == 1 else t_interval(values)


def _verdict(states: Iterable[str], complete: bool = True) -> str:
    """The verdict of a claim's parts: ``reproduced`` if every part holds (and nothing is
    missing), ``in some regimes`` if some part holds, ``not reproduced`` if every part fails,
    ``inconclusive`` otherwise, ``not measured`` without parts."""
    states = list(states)
    if not states:
        return "not measured"
    if all(s == "holds" for s in states):
        return "reproduced" if complete else "in some regimes"
    if "holds" in states:
        return "in some regimes"
    return "not reproduced" if all(s == "fails" for s in states) else "inconclusive"


def _where(verdict: str, parts: list[tuple[str, str]]) -> str:
    """Where a verdict holds: ``all measured``, ``none measured``, or the parts that hold
    (and, for ``inconclusive``, the parts whose interval decides nothing)."""
    if verdict in ("reproduced", "not reproduced"):
        return {"reproduced": "all measured", "not reproduced": "none measured"}[verdict]
    state = "holds" if verdict == "in some regimes" else "inconclusive"
    named = ", ".join(name for name, s in parts if s == state)
    return named if verdict == "in some regimes" else f"inconclusive: {named}"


def _difference(frame: pd.DataFrame, a: Mapping[str, str], b: Mapping[str, str],
                value: str, unit: str) -> tuple[float, float, float] | None:
    """Mean and t interval of ``b - a`` paired by ``unit`` (seed or trial: common random
    numbers), over the units both have; ``value`` averaged per unit. None without two."""
    means = []
    for where in (a, b):
        hit = frame
        for column, v in where.items():
            hit = hit[hit[column] == v]
        means.append(hit.groupby(unit)[value].mean())
    diff = (means[1] - means[0]).dropna()
    if len(diff) < 2:
        return None
    return (float(diff.mean()), *t_interval(diff.to_numpy()))


def _faithful(table: pd.DataFrame | None) -> pd.DataFrame | None:
    """The faithful-TRPO rows of a Table II frame (the paper's method; the plus policy searches
    are beyond the claims) with a ``regime`` column (``whole_region`` where it has none)."""
    if table is None:
        return None
    if "policy_search" in table:
        table = table[table.policy_search == "trpo"]
    if "regime" not in table:
        table = table.assign(regime="whole_region")
    return table


def _table2(src: Sources) -> pd.DataFrame | None:
    """``robot_tasks/table2.csv``'s faithful-TRPO rows."""
    return _faithful(src.read("robot_tasks", "table2.csv"))


def _regimes_of(table: pd.DataFrame) -> list[str]:
    order = ["whole_region", "paper"]
    present = list(dict.fromkeys(table.regime))
    return [r for r in order if r in present] + [r for r in present if r not in order]


def _regime_name(src: Sources, regime: str) -> str:
    if regime == "paper":
        placement = src.config("robot_tasks").get("paper_placement")
        return "paper placement" + (f" ({PLACEMENT_NAMES.get(placement, placement)})"
                                    if placement else "")
    return PLACEMENT_NAMES.get(regime, regime)


def _attempts(src: Sources) -> str:
    protocol = src.config("robot_tasks")
    if "n_iterations" in protocol and "n_attempts" in protocol:
        return f", {protocol['n_iterations'] * protocol['n_attempts']} attempts"
    return ""


def _paper_robot(table: pd.DataFrame, trained_in: str = "robot") -> pd.DataFrame:
    return table[(table.perception_variant == "paper") & (table.trained_in == trained_in)]


def _cell(frame: pd.DataFrame, **where: str) -> pd.Series | None:
    hit = frame
    for column, value in where.items():
        hit = hit[hit[column] == value]
    return None if hit.empty else hit.iloc[0]


def _over_draws(src: Sources, regime: str, task: str, distractors: str,
                minus: str | None = None) -> tuple[float, float, float, str] | None:
    """Mean, 95 % interval and span (``"3 draws × 10 seeds"``) of a faithful-TRPO Table II cell
    (paper perception, trained on the robot) over the layers' training draws *and* the seeds:
    ``draws/runs.csv`` as a ``[draw, seed]`` table, :func:`dppt.stats.crossed_components`.
    With ``minus``, of the difference ``distractors - minus``, paired by draw and seed. None
    where the model-draw study did not run the cell on 2 draws and 2 seeds."""
    runs = src.read("draws", "runs.csv")
    if runs is None:
        return None
    runs = runs[(runs.policy_search == "trpo") & (runs.regime == regime) & (runs.task == task)]

    def pivot(condition: str) -> pd.DataFrame:
        frame = runs[runs.distractors == condition]
        return frame.pivot(index="draw", columns="seed", values="mean_reward")

    table = pivot(distractors) - (pivot(minus) if minus is not None else 0.0)
    table = table.dropna(axis=1).to_numpy(dtype=np.float64)  # the seeds every draw has
    if table.shape[0] < 2 or table.shape[1] < 2:
        return None
    c = crossed_components(table)
    return c.mean, c.low, c.high, f"{table.shape[0]} draws × {table.shape[1]} seeds"


def _spans(spans: Iterable[str]) -> str:
    """What the intervals of a claim's parts span: ``", over 3 draws × 10 seeds"``."""
    spans = list(dict.fromkeys(spans))
    return f", over {' or '.join(spans)}" if spans else ""


def _label(src: Sources, regime: str, task: str) -> str:
    return f"{_regime_name(src, regime)} {TASK_LABELS.get(task, task)}"
