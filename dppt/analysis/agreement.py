"""Agreement with the paper, cell by cell: every number of the paper's Tables I and II, and the
distractor costs they imply, beside ours (docs/replication.md, *Agreement with the paper*).

A number the paper prints is one run of its protocol: a Table I cell the mean of 3 trials with
one behaviour model, a Table II cell one seed of 12 attempts with one training draw of each
layer. A cell *agrees* when the paper's number lies inside the 95 % prediction interval of one
such run, from our runs of the cell (:func:`protocol_prediction`: the spread of our seeds and,
where the cell ran on several training draws of the layers, of the draws).

- **Table I**, 16 cells: ``reaching/evaluation.csv``; TRPO adds the behaviour-model study's
  further draws of Table I's VAE (``behavior_study/evaluation.csv``).
- **Table II**, 6 cells per placement regime: faithful TRPO, paper ``f_p``, trained on the
  robot (``draws/runs.csv``, else ``robot_tasks/evaluation.csv``'s seeds of one draw).
- **Distractor costs**, 4 per regime: known and unknown minus none, paired by draw and seed,
  relative to our mean without distractors; tested where the task learned.

``dppt reproduce`` writes the cells beside ``claims.csv`` (:func:`write_paper_agreement`),
``dppt verify DIR --reference paper`` for any reproduction (:func:`verify_paper`);
:func:`summary_table` gives the "k of n" per table and regime that the README and index show.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as _stats

from dppt.analysis import sides
from dppt.analysis.evidence import PLACEMENT_NAMES, TASK_LABELS, UNKNOWN_MIN_NONE
from dppt.analysis.spread import Side
from dppt.experiments.behavior_study import REFERENCE as STUDY_REFERENCE
from dppt.experiments.reaching import TARGET_SETS, paper_value
from dppt.experiments.robot_tasks import PAPER_TABLE2
from dppt.io import write_csv
from dppt.protocols import PAPER_ALGORITHMS, REWARD_TYPES, ROBOT_TASKS
from dppt.sim.tasks import DISTRACTOR_FAMILIES
from dppt.stats import LEVEL

#: the paper's protocol per table: how many trials (Table I) or seeds (Table II) one of its
#: printed numbers averages (Sec. IV-A: "three independent trials"; Sec. IV-B: one robot run of
#: 12 attempts per cell)
FILE = "paper_agreement.csv"  #: beside claims.csv in results/
PAPER_RUNS = {"Table I": 3, "Table II": 1, "distractor cost": 1}
TABLES = tuple(PAPER_RUNS)
ALGORITHM_LABELS = {"trpo": "TRPO", "vpg": "VPG", "reps": "REPS", "cem": "CEM"}
COLUMNS = ("table", "regime", "row", "column", "paper", "ours", "low", "high", "agrees",
           "off_by", "paper_runs", "draws", "runs", "df")


@dataclass(frozen=True)
class Prediction:
    """Our mean of a cell and the 95 % prediction interval of one run of the paper's protocol.

    ``draws`` x ``runs`` is what it was computed from (training draws of the layers x trials or
    seeds per draw); ``df`` the interval's (Satterthwaite) degrees of freedom.
    """

    centre: float
    low: float
    high: float
    draws: int
    runs: int
    df: float

    def holds(self, value: float) -> bool:
        return bool(self.low <= value <= self.high)

    def off_by(self, value: float) -> float:
        """How far ``value`` lies outside the interval (0 inside; signed: below is negative)."""
        return float(min(0.0, value - self.low) + max(0.0, value - self.high))


def protocol_prediction(table: np.ndarray, m: int, level: float = LEVEL) -> Prediction:
    """The prediction interval of the mean of ``m`` new runs on one *new* training draw, from
    ``table[d, s]``: run ``s`` (a trial's seed) of draw ``d``, every draw on the same seeds.

    The model is ``y = mu + a_d + b_s + e`` (draw, seed and residual all random, as in
    :func:`dppt.stats.crossed_components`). One new draw with ``m`` new seeds has the variance
    ``var_a + (var_b + var_e) / m``; our mean adds its own, ``(MS_d + MS_s - MS_e) / (D S)``.
    Each component is estimated from the mean squares and counts as zero where it comes out
    negative; the degrees of freedom are Satterthwaite's. With one draw (``D = 1``) this is the
    seeds-only ``mean ± t(S-1) · sd · sqrt(1/m + 1/S)``: it then leaves the draw term out.
    Needs ``S >= 2``; a table with a NaN is an error (keep the seeds every draw has).
    """
    y = np.asarray(table, dtype=np.float64)
    if y.ndim == 1:
        y = y[None, :]
    n_d, n_s = y.shape
    if n_s < 2 or not np.isfinite(y).all():
        raise ValueError(f"needs a finite draws x seeds table with at least 2 seeds, got {y.shape}")
    mean = float(y.mean())
    if n_d == 1:
        sd = float(y.std(ddof=1))
        half = float(_stats.t.ppf(0.5 + level / 2, n_s - 1) * sd * np.sqrt(1 / m + 1 / n_s))
        return Prediction(mean, mean - half, mean + half, 1, n_s, float(n_s - 1))
    draw_means, seed_means = y.mean(axis=1), y.mean(axis=0)
    dfs = {"d": n_d - 1, "s": n_s - 1, "e": (n_d - 1) * (n_s - 1)}
    residual = y - draw_means[:, None] - seed_means[None, :] + mean
    ms = {"d": n_s * float(((draw_means - mean) ** 2).sum()) / dfs["d"],
          "s": n_d * float(((seed_means - mean) ** 2).sum()) / dfs["s"],
          "e": float((residual ** 2).sum()) / dfs["e"]}
    # the prediction variance as a sum of c_k · MS_k: the draw component (MS_d - MS_e) / S
    # weighs 1 + 1/D (the new draw and our mean's), the seed one (MS_s - MS_e) / D weighs
    # 1/m + 1/S, the residual MS_e weighs 1/m + 1/(D S)
    c = {"d": 0.0, "s": 0.0, "e": 1 / m + 1 / (n_d * n_s)}
    if ms["d"] > ms["e"]:
        weight = (1 + 1 / n_d) / n_s
        c["d"] += weight
        c["e"] -= weight
    if ms["s"] > ms["e"]:
        weight = (1 / m + 1 / n_s) / n_d
        c["s"] += weight
        c["e"] -= weight
    variance = sum(c[k] * ms[k] for k in ms)
    denominator = sum((c[k] * ms[k]) ** 2 / dfs[k] for k in ms)
    df = variance ** 2 / denominator if denominator > 0 else float("inf")
    half = float(_stats.t.ppf(0.5 + level / 2, max(df, 1.0)) * np.sqrt(max(variance, 0.0)))
    return Prediction(mean, mean - half, mean + half, n_d, n_s, float(df))


def _draws_by_seeds(frame: pd.DataFrame, column: str, value: str = "mean_reward"
                    ) -> np.ndarray:
    """``frame`` as a draws x seeds table (``column``: the seed column), the seeds every draw
    has."""
    table = frame.pivot_table(index="draw", columns=column, values=value, aggfunc="mean")
    return table.dropna(axis=1).to_numpy(dtype=np.float64)


def _row(table: str, regime: str, row: str, column: str, paper: float,
         p: Prediction | None, note_value: float | None = None) -> dict:
    """One output row; ``p`` None: not tested (``ours`` may still say what we measured)."""
    tested = p is not None and np.isfinite(paper)
    return {"table": table, "regime": regime, "row": row, "column": column, "paper": paper,
            "ours": p.centre if p is not None else note_value,
            "low": p.low if p is not None else np.nan,
            "high": p.high if p is not None else np.nan,
            "agrees": p.holds(paper) if tested else None,
            "off_by": p.off_by(paper) if tested else np.nan,
            "paper_runs": PAPER_RUNS[table], "draws": p.draws if p is not None else 0,
            "runs": p.runs if p is not None else 0, "df": p.df if p is not None else np.nan}


# ------------------------------------------------------------------------------------ Table I
def _table1_runs(side: Side) -> pd.DataFrame | None:
    """Every faithful Table I trial as ``algorithm, reward_type, targets, draw, trial,
    mean_reward`` (evaluated with the reward it was trained with): the reaching stage's as
    draw 0, and the behaviour-model study's further draws of the same VAE (``..._draw<d>``)."""
    reaching = side.table("reaching", "evaluation.csv")
    if reaching is None:
        return None
    keep = ["algorithm", "reward_type", "targets", "trial", "mean_reward"]
    frames = [reaching[reaching.variant == "faithful"].assign(draw=0)]
    study = side.table("behavior_study", "evaluation.csv")
    if study is not None:
        draws = study[study.model.str.startswith(f"{STUDY_REFERENCE}_draw")
                      & (study.variant == "faithful")]
        frames.append(draws.assign(draw=draws.model.str.rsplit("_draw", n=1).str[1].astype(int)))
    runs = pd.concat(frames, ignore_index=True)
    runs = runs[runs.eval_reward == runs.reward_type]
    return runs[[*keep, "draw"]]


def table1_cells(side: Side) -> Iterator[dict]:
    """Table I's 16 cells, each against the prediction of a 3-trial mean."""
    runs = _table1_runs(side)
    for algorithm in PAPER_ALGORITHMS:
        for targets in TARGET_SETS:
            for reward_type in REWARD_TYPES:
                paper = paper_value(algorithm, targets, reward_type)
                frame = None if runs is None else runs[
                    (runs.algorithm == algorithm) & (runs.targets == targets)
                    & (runs.reward_type == reward_type)]
                table = None if frame is None or frame.empty else _draws_by_seeds(frame, "trial")
                p = (protocol_prediction(table, PAPER_RUNS["Table I"])
                     if table is not None and table.shape[1] >= 2 else None)
                yield _row("Table I", "", ALGORITHM_LABELS.get(algorithm, algorithm),
                           f"{targets} {reward_type}", paper, p)


# ----------------------------------------------------------------------------------- Table II
def _table2_runs(side: Side) -> pd.DataFrame | None:
    """Faithful TRPO's Table II runs (paper ``f_p``, trained on the robot) as ``task, regime,
    distractors, draw, seed, mean_reward``: the draws stage's, else the robot-task stage's seeds
    of its one draw."""
    runs = side.table("draws", "runs.csv")
    if runs is not None:
        return runs[runs.policy_search == "trpo"]
    evaluation = side.table("robot_tasks", "evaluation.csv")
    if evaluation is None:
        return None
    e = evaluation
    for column, value in (("perception_variant", "paper"), ("trained_in", "robot"),
                          ("policy_search", "trpo")):
        e = e[e[column] == value] if column in e else e
    if "attempts" in e:  # Table II's budget: the most attempts of each task and regime
        e = e[e.attempts == e.groupby(["task", "regime"]).attempts.transform("max")]
    return (e.groupby(["task", "regime", "distractors", "seed"], as_index=False)["reward"]
            .mean().rename(columns={"reward": "mean_reward"}).assign(draw=0))


def _regimes(runs: pd.DataFrame | None) -> list[str]:
    if runs is None:
        return []
    return sorted(set(runs.regime), key=lambda r: (r != "whole_region", r))


def regime_label(regime: str) -> str:
    """``whole region`` or ``paper placement``: the regime a Table II row is from."""
    return "paper placement" if regime == "paper" else PLACEMENT_NAMES.get(regime, regime)


def table2_cells(side: Side) -> Iterator[dict]:
    """Table II's 6 cells per regime, each against the prediction of one seed of 12 attempts,
    and the distractor costs relative to none (4 per regime)."""
    runs = _table2_runs(side)
    for regime in _regimes(runs):
        label = regime_label(regime)
        for task in ROBOT_TASKS:
            cell = runs[(runs.regime == regime) & (runs.task == task)]
            tables = {c: _draws_by_seeds(cell[cell.distractors == c], "seed")
                      for c in DISTRACTOR_FAMILIES}
            for c, paper in zip(DISTRACTOR_FAMILIES, PAPER_TABLE2[task], strict=True):
                p = (protocol_prediction(tables[c], PAPER_RUNS["Table II"])
                     if tables[c].size and tables[c].shape[1] >= 2 else None)
                yield _row("Table II", label, TASK_LABELS[task], c, paper, p)
            yield from _cost_cells(label, task, tables)


def _cost_cells(label: str, task: str, tables: dict[str, np.ndarray]) -> Iterator[dict]:
    """Known and unknown minus none, relative to our mean without distractors, paired by draw and
    seed; untested (``ours`` NaN) where the task did not learn (none at most 0.5)."""
    none = tables["none"]
    for c in DISTRACTOR_FAMILIES[1:]:
        paper = PAPER_TABLE2[task][DISTRACTOR_FAMILIES.index(c)] / PAPER_TABLE2[task][0] - 1
        column = c
        if none.size == 0 or none.shape != tables[c].shape or none.shape[1] < 2:
            yield _row("distractor cost", label, TASK_LABELS[task], column, paper, None)
            continue
        level = float(none.mean())
        if level <= UNKNOWN_MIN_NONE:
            yield _row("distractor cost", label, TASK_LABELS[task], column, paper, None)
            continue
        d = protocol_prediction(tables[c] - none, PAPER_RUNS["distractor cost"])
        scaled = Prediction(d.centre / level, d.low / level, d.high / level, d.draws, d.runs,
                            d.df)
        yield _row("distractor cost", label, TASK_LABELS[task], column, paper, scaled)


# ------------------------------------------------------------------------------------ summary
def paper_agreement(side: Side) -> pd.DataFrame:
    """Every cell of :data:`TABLES` (columns :data:`COLUMNS`); ``agrees`` is None where the cell
    could not be tested (no runs, or a distractor cost where the task did not learn)."""
    rows = [*table1_cells(side), *table2_cells(side)]
    return pd.DataFrame.from_records(rows, columns=list(COLUMNS))


def agreement_counts(cells: pd.DataFrame) -> pd.DataFrame:
    """Per table and regime: ``agree`` of ``tested`` cells, and ``cells`` in all."""
    tested = cells[cells.agrees.notna()]
    keys = ["table", "regime"]
    counts = cells.groupby(keys, sort=False).size().rename("cells").to_frame()
    counts["tested"] = tested.groupby(keys, sort=False).size()
    counts["agree"] = tested[tested.agrees.astype(bool)].groupby(keys, sort=False).size()
    return counts.fillna(0).astype(int).reset_index()


def counts_text(counts: pd.DataFrame) -> list[str]:
    """One line per table and regime: ``Table II, whole region: agrees with the paper in 2 of 6
    cells``."""
    lines = []
    for row in counts.itertuples(index=False):
        where = f"{row.table}, {row.regime}" if row.regime else row.table
        untested = row.cells - row.tested
        lines.append(f"{where}: agrees with the paper in {row.agree} of {row.tested} cells"
                     + (f" ({untested} not tested: the task did not learn)" if untested else ""))
    return lines


def format_agreement(cells: pd.DataFrame) -> str:
    """The cells as a plain-text report: every cell off the paper, then the counts."""
    lines = ["Agreement with the paper (95 % prediction interval of one run of the paper's "
             "protocol, from our runs):"]
    for row in cells.itertuples(index=False):
        if row.agrees is None:
            continue
        where = f"{row.table}{', ' + row.regime if row.regime else ''}: {row.row}, {row.column}"
        scale = 100 if row.table == "distractor cost" else 1
        unit = " %" if scale == 100 else ""
        verdict = "agrees" if row.agrees else "off"
        lines.append(f"  {verdict:6} {where}: paper {row.paper * scale:+.2f}{unit}, ours "
                     f"{row.ours * scale:+.2f}{unit} [{row.low * scale:+.2f}, "
                     f"{row.high * scale:+.2f}] ({row.draws} draw(s) x {row.runs} runs)")
    lines += ["", *counts_text(agreement_counts(cells))]
    return "\n".join(lines)


def summary_table(cells: pd.DataFrame) -> pd.DataFrame:
    """The counts as a table (the README's and the index's): per table and regime, ``agrees``
    ("k of n" tested cells) and the cells off the paper, by row (``VPG: all``)."""
    rows, index = [], []
    for row in agreement_counts(cells).itertuples(index=False):
        frame = cells[(cells.table == row.table) & (cells.regime == row.regime)]
        off = frame[frame.agrees.notna() & ~frame.agrees.astype(bool)]
        names = []
        for label, group in off.groupby("row", sort=False):
            whole = len(group) == (frame.row == label).sum()
            names.append(f"{label}: {'all' if whole else ', '.join(group.column)}")
        untested = row.cells - row.tested
        rows.append([f"{row.agree} of {row.tested}"
                     + (f" ({untested} not tested)" if untested else ""),
                     "; ".join(names) or "none"])
        index.append(f"{row.table}, {row.regime}" if row.regime else row.table)
    return pd.DataFrame(rows, columns=["agrees with the paper", "off the paper"],
                        index=pd.Index(index, name="cells"))


def folder_side(results: Path, stage_dirs: Mapping[str, Path] | None = None) -> Side:
    """The stage folders of ``results`` (``<results>/<stage>``), ``stage_dirs`` overriding some
    (``dppt reproduce --only`` writes some stages elsewhere), as a side to read."""
    dirs = {s: results / s for s in sides.STAGE_NAMES if (results / s).is_dir()}
    dirs |= {stage: Path(folder) for stage, folder in (stage_dirs or {}).items()}
    return sides.Side(str(results), dirs, results)


def write_paper_agreement(results: Path, stage_dirs: Mapping[str, Path] | None = None
                          ) -> Path:
    """:func:`paper_agreement` of the stage outputs, written to ``<results>/paper_agreement.csv``
    (as :func:`dppt.analysis.claims.write_claims` writes the claims beside them)."""
    return write_csv(Path(results) / FILE, paper_agreement(folder_side(Path(results),
                                                                       stage_dirs)))


def verify_paper(path: str | Path | None = None, out: str | Path | None = None
                 ) -> tuple[pd.DataFrame, Path]:
    """``dppt verify DIR --reference paper``: the cells of the reproduction in ``path``
    (:func:`dppt.analysis.sides.locate`), written to ``out`` (default: the reproduction's
    ``paper_agreement.csv``)."""
    side = sides.locate(path)
    cells = paper_agreement(side)
    home = side.results or side.home or Path(".")
    return cells, write_csv(Path(out) if out is not None else Path(home) / FILE, cells)


__all__ = ["COLUMNS", "FILE", "PAPER_RUNS", "Prediction", "agreement_counts", "counts_text",
           "folder_side", "format_agreement", "paper_agreement", "protocol_prediction",
           "summary_table", "table1_cells", "table2_cells", "verify_paper",
           "write_paper_agreement"]
