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
``<results>/claims.csv``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dppt.analysis.records import read_json
from dppt.io import write_csv
from dppt.protocols import REWARD_TYPES, ROBOT_TASKS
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


# ----------------------------------------------------------------------------------- sources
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


# ------------------------------------------------------------------ intervals and verdicts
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


# ------------------------------------------------------------------------------ table II rows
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


# ------------------------------------------------------------------------------------ claims
def claim_trpo_fastest(src: Sources) -> dict[str, str]:
    """Sec. IV-B, the reaching learning curves (the paper's Fig. 6): TRPO learns
    fastest of TRPO, REPS, CEM and VPG.

    Rule, on ``reaching/curves.csv``, faithful variant: per reward type, an algorithm's area is
    its mean ``mean_reward`` over iterations, per trial. The part holds if the t interval of
    TRPO's area minus the best other algorithm's, paired by trial, lies above 0, fails if below,
    else is inconclusive (:func:`_verdict` combines the parts); ``not measured`` without the
    file, TRPO or a second algorithm.
    """
    claim = "TRPO learns fastest of the four algorithms"
    curves = src.read("reaching", "curves.csv")
    if curves is None:
        return _row(claim, "not measured", "none measured (no reaching/curves.csv)", [])
    faithful = curves[curves.variant == "faithful"]
    area = faithful.groupby(["reward_type", "algorithm"]).mean_reward.mean()
    parts, notes = [], []
    for reward in REWARD_TYPES:
        if reward not in area.index.get_level_values(0):
            continue
        scores = area[reward].sort_values(ascending=False)
        if "trpo" not in scores or len(scores) < 2:
            continue
        best = scores.drop("trpo").index[0]
        panel = faithful[faithful.reward_type == reward]
        diff = _difference(panel, {"algorithm": best}, {"algorithm": "trpo"},
                           "mean_reward", "trial")
        if diff is None:
            continue
        parts.append((f"reward {reward}", _above(diff[1], diff[2], 0.0)))
        notes.append(f"{reward}: TRPO minus {best.upper()} {_signed(diff[0])} {_ci(*diff[1:])}")
    if not parts:
        return _row(claim, "not measured", "none measured (no TRPO and second algorithm)",
                    [src.evidence("reaching", "curves.csv")])
    verdict = _verdict(s for _, s in parts)
    return _row(claim, verdict, f"{_where(verdict, parts)} (faithful variant, mean reward over "
                f"the curve; {'; '.join(notes)})",
                [src.evidence("reaching", "curves.csv"),
                 src.evidence("reaching", "fig6_reaching_curves.png")])


def claim_table1_trpo(src: Sources) -> dict[str, str]:
    """Sec. IV-B, Table I: faithful TRPO with the continuous reward reaches 0.57 on the training
    and 0.55 on novel targets.

    Rule, on ``reaching/table1.csv`` (faithful TRPO, trained and scored with the continuous
    reward): a target set holds if its t interval lies above the paper's value minus 0.05,
    fails if below it, else is inconclusive. Both hold: ``reproduced``. Otherwise
    ``in some regimes`` if, on novel targets, a (training targets, KL step) cell of
    ``regimes/reaching.csv``, a behaviour model of ``behavior_study/models.csv`` or a reaching
    factor cell of ``behavior_study/factors_summary.csv`` holds (the best is named), else
    ``not reproduced`` if a target set fails, ``inconclusive`` if none does. The behaviour
    study's strongest predictor (``behavior_study/correlations.csv``) is quoted beside it.
    """
    claim = "Table I: TRPO reaches 0.57 / 0.55 (training / novel, continuous)"
    table = src.read("reaching", "table1.csv")
    rows = None if table is None else table[
        (table.algorithm == "trpo") & (table.variant == "faithful")
        & (table.reward_type == "continuous") & (table.eval_reward == "continuous")]
    if rows is None or rows.empty:
        return _row(claim, "not measured", "none measured (no faithful TRPO in Table I)", [])
    parts, notes = [], []
    for targets in ("training", "novel"):
        hit = _cell(rows, targets=targets)
        if hit is None:
            continue
        paper = PAPER_TABLE1[targets] if pd.isna(hit.paper) else float(hit.paper)
        parts.append((targets, _above(hit.ci_low, hit.ci_high, paper - TABLE1_TOLERANCE)))
        notes.append(f"{targets} {_n(hit.mean_reward)} {_ci(hit.ci_low, hit.ci_high)} "
                     f"vs {_n(paper)}")
    evidence = [src.evidence("reaching", "table1.csv", rows.index)]
    ours = "paper protocol: " + ", ".join(notes)
    states = [s for _, s in parts]  # both values are the claim: one failing fails it
    verdict = ("reproduced" if states == ["holds"] * 2 else "not reproduced"
               if "fails" in states else "inconclusive")
    if verdict == "reproduced":
        return _row(claim, verdict, f"all measured ({ours})", evidence)
    cells = _table1_regimes(src, evidence)
    if not cells:
        return _row(claim, verdict, f"{_where(verdict, parts)} ({ours}; regime map and "
                    "behaviour study not measured)", evidence)
    threshold = PAPER_TABLE1["novel"] - TABLE1_TOLERANCE
    good = sorted((v[0], k) for k, v in cells.items() if _above(v[1], v[2], threshold)
                  == "holds")
    study = _study_predictor(src, evidence)
    if not good:
        best = max(cells, key=lambda k: cells[k][0])
        mean, low, high = cells[best]
        return _row(claim, verdict, f"{_where(verdict, parts)} ({ours}; none of {len(cells)} "
                    f"regime cells, behaviour models and reaching factors above "
                    f"{_n(threshold)}; best: {best}, novel {_n(mean)} {_ci(low, high)}{study})",
                    evidence)
    best = good[-1][1]
    mean, low, high = cells[best]
    return _row(claim, "in some regimes",
                f"{best}: novel {_n(mean)} {_ci(low, high)} ({len(good)} of {len(cells)} "
                f"cells above {_n(threshold)}; {ours}{study})", evidence)


def _table1_regimes(src: Sources, evidence: list[str]) -> dict[str, tuple[float, float, float]]:
    """Faithful TRPO's novel-target (continuous) mean and t interval in every setting beyond
    Table I's: the reaching map's cells, the behaviour study's models (today's VAE aside: it
    is Table I) and reaching factor cells, by a label naming it."""
    cells: dict[str, tuple[float, float, float]] = {}
    grid = src.read("regimes", "reaching.csv")
    if grid is not None and not grid.empty:
        evidence.append(src.evidence("regimes", "reaching.csv"))
        cells |= {f"{n} training targets, KL {kl:g}": (frame.novel_continuous.mean(),
                                                        *t_interval(frame.novel_continuous))
                  for (n, kl), frame in grid.groupby(["n_targets", "max_kl"])}
    models = src.read("behavior_study", "models.csv")
    if models is not None and "trpo_continuous" in models:
        evidence.append(src.evidence("behavior_study", "models.csv"))
        cells |= {f"behaviour model {r.model}": (r.trpo_continuous, r.trpo_continuous_low,
                                                 r.trpo_continuous_high)
                  for r in models.itertuples() if r.model != STUDY_REFERENCE}
    factors = src.read("behavior_study", "factors_summary.csv")
    if factors is not None and not factors.empty:
        evidence.append(src.evidence("behavior_study", "factors_summary.csv"))
        cells |= {f"target region area {r.region_area:g}, initial std {r.init_std:g}":
                  (r.novel_reward, r.ci_low, r.ci_high) for r in factors.itertuples()
                  if not (r.region_area == 1 and r.init_std == 1)}
    return cells


def _study_predictor(src: Sources, evidence: list[str]) -> str:
    """``; strongest predictor across the behaviour models: <measure>, rho ... [..]`` (with
    whether it survives the Bonferroni correction over the measures), or ``""``."""
    table = src.read("behavior_study", "correlations.csv")
    if table is None or table.empty:
        return ""
    rows = table[(table.search == "trpo") & table.spearman.notna()]
    if rows.empty:
        return ""
    top = rows.loc[rows.spearman.abs().idxmax()]
    evidence.append(src.evidence("behavior_study", "correlations.csv"))
    survives = "survives" if bool(top.excludes_zero_adjusted) else "does not survive"
    return (f"; strongest predictor across {int(top.n_models)} behaviour models: "
            f"{top.measure}, Spearman {_signed(top.spearman)} {_ci(top.ci_low, top.ci_high)} "
            f"({survives} Bonferroni over {len(rows)} measures)")


def claim_robot_learns(src: Sources) -> dict[str, str]:
    """Sec. IV-C, Table II: both robot tasks learn within 180 attempts (mean reward above 1.0
    without distractors, the paper's 1.13 grasping and 1.58 throwing).

    Rule, on ``robot_tasks/table2.csv`` (paper perception, trained on the robot, no
    distractors): a task holds in a regime if its interval lies above 1.0, fails if below; the
    interval spans the draws and the seeds where the model-draw study ran the cell
    (:func:`_over_draws`), else it is the t interval over seeds. ``reproduced`` if both tasks
    hold in the whole region; ``in some regimes`` if both hold in the paper's placement, or in a
    (placement, KL step) cell of ``regimes/robot.csv`` at its smallest budget (the widest such
    placement is named); else ``not reproduced`` if both whole-region parts fail,
    ``inconclusive`` otherwise.
    """
    claim = ("The robot tasks learn within 180 attempts: Table II > 1.0 without distractors "
             "for both tasks")
    table, grid = _table2(src), src.read("regimes", "robot.csv")
    rows = None if table is None else _paper_robot(table)
    rows = rows[rows.distractors == "none"] if rows is not None else None
    if (rows is None or rows.empty) and (grid is None or grid.empty):
        return _row(claim, "not measured", "none measured (no Table II, no regime map)", [])
    evidence, notes, states = [], [], {}
    if rows is not None and not rows.empty:
        evidence.append(src.evidence("robot_tasks", "table2.csv", rows.index))
        for regime in _regimes_of(rows):
            here = rows[rows.regime == regime].set_index("task")
            cells = {t: _over_draws(src, regime, t, "none")
                     or (here.mean_reward[t], here.ci_low[t], here.ci_high[t],
                         f"{here.n_seeds[t]} seeds" if "n_seeds" in here else "seeds")
                     for t in ROBOT_TASKS if t in here.index}
            states[regime] = [_above(c[1], c[2], SUCCESS_REWARD) for c in cells.values()] \
                + ["missing"] * (len(ROBOT_TASKS) - len(cells))
            notes.append(f"{_regime_name(src, regime)}{_spans(c[3] for c in cells.values())}: "
                         + ", ".join(f"{TASK_LABELS.get(t, t)} {_n(c[0])} {_ci(c[1], c[2])}"
                                     for t, c in cells.items()))
            if any(" draws" in c[3] for c in cells.values()):
                evidence.append(src.evidence("draws", "runs.csv"))
    attempts = _attempts(src)
    passing = [r for r, s in states.items() if all(x == "holds" for x in s)]
    if "whole_region" in passing:
        return _row(claim, "reproduced", f"all measured (whole region{attempts}; "
                    f"{'; '.join(notes)})", evidence)
    if "paper" in passing:
        return _row(claim, "in some regimes", f"{_regime_name(src, 'paper')}{attempts} "
                    f"({'; '.join(notes)})", evidence)
    found, larger = None, []
    if grid is not None and not grid.empty:
        evidence.append(src.evidence("regimes", "robot.csv"))
        smallest = min(grid.attempts)
        width = {p: i for i, p in enumerate(PLACEMENT_NAMES)}
        for (budget, placement, max_kl), cell in grid.groupby(["attempts", "placement",
                                                                "max_kl"]):
            per_task = {t: (f.mean_reward.mean(), *t_interval(f.mean_reward))
                        for t, f in cell.groupby("task")}
            if not all(t in per_task and _above(*per_task[t][1:], SUCCESS_REWARD) == "holds"
                       for t in ROBOT_TASKS):
                continue
            key = (width.get(placement, -1), -max_kl)
            label = (f"placement {PLACEMENT_NAMES.get(placement, placement)}, KL {max_kl:g}, "
                     f"{budget} attempts (" + ", ".join(
                         f"{TASK_LABELS.get(t, t)} {_n(v[0])} {_ci(*v[1:])}"
                         for t, v in per_task.items()) + ")")
            if budget == smallest:
                found = max(found, (key, label)) if found else (key, label)
            else:
                larger.append((budget, key, label))
    if found:
        return _row(claim, "in some regimes",
                    found[1] + (f" ({'; '.join(notes)})" if notes else ""), evidence)
    if larger:  # the smallest larger budget, then the widest placement, then the smaller KL
        _, _, label = min(larger, key=lambda x: (x[0], -x[1][0], -x[1][1]))
        notes.append(f"only with more attempts: {label}")
    whole = states.get("whole_region", [])
    verdict = ("not reproduced" if whole and all(s == "fails" for s in whole)
               else "inconclusive")
    budget = f" at{attempts[1:]}" if attempts else ""
    where = f"none measured{budget}" if verdict == "not reproduced" else \
        f"inconclusive{budget}"
    return _row(claim, verdict, where + (f" ({'; '.join(notes)})" if notes else ""), evidence)


def _pairs(src: Sources, compare: str, trained_in: str = "robot", against: str = "none"
           ) -> list[tuple[str, str, pd.Series, tuple[float, float, float], str]]:
    """(regime, task, reference row, paired difference, span) for every regime and task of
    Table II (paper perception) that has ``against`` and ``compare``: distractor conditions of
    the robot-trained policy, or ``compare="sim"`` (the sim-trained policy without distractors).
    The difference is ``compare - against``: its mean and interval over the draws and seeds
    where the model-draw study ran both cells (:func:`_over_draws`; the reference row's
    ``mean_reward`` is then that study's mean too), else its t interval over seeds, paired by
    seed on ``robot_tasks/evaluation.csv``. ``span``: what the interval spans."""
    table, evaluation = _table2(src), _faithful(src.read("robot_tasks", "evaluation.csv"))
    if table is None or evaluation is None:
        return []
    robot = _paper_robot(table)
    evaluation = evaluation[evaluation.perception_variant == "paper"]
    pairs = []
    for regime in _regimes_of(table):
        for task in ROBOT_TASKS:
            ref = _cell(robot, regime=regime, task=task, distractors=against)
            base = {"regime": regime, "task": task, "trained_in": "robot",
                    "distractors": against}
            other = ({**base, "trained_in": "sim"} if compare == "sim"
                     else {**base, "distractors": compare})
            drawn = (_over_draws(src, regime, task, compare, minus=against)
                     if compare != "sim" else None)
            if drawn is not None and ref is not None:
                ref = ref.copy()
                ref["mean_reward"] = _over_draws(src, regime, task, against)[0]
                pairs.append((regime, task, ref, drawn[:3], drawn[3]))
                continue
            diff = _difference(evaluation, base, other, "reward", "seed")
            if ref is not None and diff is not None:
                seeds = evaluation[(evaluation.regime == regime) & (evaluation.task == task)]
                pairs.append((regime, task, ref, diff, f"{seeds.seed.nunique()} seeds"))
    return pairs


def _complete(pairs: list) -> bool:
    """Whether every regime of ``pairs`` has every task (a claim about both tasks)."""
    return all(sum(p[0] == r for p in pairs) == len(ROBOT_TASKS) for r in {p[0] for p in pairs})


def _pair_evidence(src: Sources, pairs: list) -> list[str]:
    rows = [p[2].name for p in pairs]
    drawn = [src.evidence("draws", "runs.csv")] if any(" draws" in p[4] for p in pairs) else []
    return ([src.evidence("robot_tasks", "table2.csv", rows),
             src.evidence("robot_tasks", "evaluation.csv"), *drawn] if rows else [])


def _pair_notes(src: Sources, pairs: list, describe: Callable) -> str:
    by_regime: dict[str, list[str]] = {}
    for p in pairs:
        by_regime.setdefault(_regime_name(src, p[0]), []).append(
            f"{TASK_LABELS.get(p[1], p[1])} {describe(p)}")
    return "; ".join(f"{r}: {', '.join(v)}" for r, v in by_regime.items())


def _pairs_row(src: Sources, claim: str, compared: str, pairs: list,
               parts: list[tuple[str, str]], describe: Callable) -> dict[str, str]:
    """The row of a claim on Table II pairs: the verdict of ``parts``, where it holds, what was
    ``compared`` and over what (:func:`_spans`), each pair's number (``describe``)."""
    verdict = _verdict((s for _, s in parts), complete=_complete(pairs))
    return _row(claim, verdict, f"{_where(verdict, parts)} ({compared}"
                f"{_spans(p[4] for p in pairs)}: {_pair_notes(src, pairs, describe)})",
                _pair_evidence(src, pairs))


def _diff_text(p: tuple) -> str:
    return f"{_signed(p[3][0])} {_ci(*p[3][1:])}"


def claim_known_distractors(src: Sources) -> dict[str, str]:
    """Sec. IV-C, Table II: known distractors cost nothing (paper: 1.11 against 1.13 grasping,
    1.58 against 1.58 throwing).

    Rule, per task and placement regime where the task learned (mean without distractors above
    0.5: two failing policies agree trivially): the interval of known minus none, paired by seed
    (and by draw, over the draws where the model-draw study ran the cell), holds inside the
    equivalence margin ±0.15 (``KNOWN_TOLERANCE``), fails entirely outside it, else is
    inconclusive; :func:`_verdict` combines the parts (``in some regimes`` at most when a regime
    has only one task that learned).
    """
    claim = "Known distractors cost nothing"
    pairs = [p for p in _pairs(src, "known") if p[2].mean_reward > UNKNOWN_MIN_NONE]
    if not pairs:  # two policies that both fail agree trivially: that measures nothing
        return _row(claim, "not measured", "none measured (no Table II with known distractors "
                    f"for a task above {UNKNOWN_MIN_NONE} without distractors)", [])
    parts = [(_label(src, p[0], p[1]), _within(*p[3][1:], KNOWN_TOLERANCE)) for p in pairs]
    return _pairs_row(src, claim, f"known minus none, margin ±{KNOWN_TOLERANCE:g}", pairs,
                      parts, _diff_text)


def claim_unknown_distractors(src: Sources) -> dict[str, str]:
    """Sec. IV-C, Table II: unknown distractors cost drastically (paper: -47 % throwing, 1.58 to
    0.83; -46 % grasping, 1.13 to 0.61).

    Rule, per task and placement regime where the task learned (mean without distractors above
    0.5): the interval of none minus unknown, paired by seed (and by draw, as for known
    distractors), holds above 25 % of the mean without distractors, fails below it, else is
    inconclusive; :func:`_verdict` combines the parts (``in some regimes`` at most when a regime
    has only one task that learned); ``not measured`` if no task learned anywhere.
    """
    claim = "Unknown distractors cost drastically (paper: −47 % throwing, −46 % grasping)"
    pairs = _pairs(src, "unknown")
    learned = [p for p in pairs if p[2].mean_reward > UNKNOWN_MIN_NONE]
    if not learned:
        scores = _pair_notes(src, pairs, lambda p: _n(p[2].mean_reward))
        return _row(claim, "not measured",
                    f"none measured (no task above {UNKNOWN_MIN_NONE} without distractors"
                    + (f": {scores})" if scores else ")"), _pair_evidence(src, pairs))

    def drop(p: tuple) -> str:
        none = p[2].mean_reward
        return f"{p[3][0] / none:+.0%} [{p[3][1] / none:+.0%}, {p[3][2] / none:+.0%}]"

    parts = [(_label(src, p[0], p[1]),
              _above(-p[3][2], -p[3][1], UNKNOWN_MIN_DROP * p[2].mean_reward))
             for p in learned]
    return _pairs_row(src, claim, f"unknown vs none, where none > {UNKNOWN_MIN_NONE}", learned,
                      parts, drop)


def claim_sim_transfer(src: Sources) -> dict[str, str]:
    """Sec. III-B: behaviour trained in simulation transfers to the robot.

    Two parts. (a) The decoder, trained on simulated trajectories, acts well on the robot: in
    ``robot_tasks/diagnosis.csv`` the behaviour ceiling chosen by robot executions, its t
    interval over seeds (the value itself where one seed measured it), lies above 1.0, per
    task. (b) A policy trained in ``sim`` and run on
    the robot does about as well as one trained on the robot: the t interval of sim minus robot
    (paper perception, no distractors, paired by seed) lies inside the equivalence margin ±0.2
    (``TRANSFER_TOLERANCE``), per task and regime where the robot-trained policy learned (above
    0.5). :func:`_verdict` combines the parts (``in some regimes`` at most when a part is not
    measured); ``not measured`` without either part.
    """
    claim = "Behaviour trained in simulation transfers to the robot"
    diagnosis = src.read("robot_tasks", "diagnosis.csv")
    ceiling = None if diagnosis is None else diagnosis[
        (diagnosis.layer == "behaviour")
        & diagnosis.detail.str.contains("chosen by robot executions", regex=False)]
    pairs = [p for p in _pairs(src, "sim") if p[2].mean_reward > UNKNOWN_MIN_NONE]
    if (ceiling is None or ceiling.empty) and not pairs:
        return _row(claim, "not measured", "none measured (no behaviour ceiling, no sim-trained "
                    "policy)", [])
    parts, notes, evidence = [], [], []
    if ceiling is not None and not ceiling.empty:
        cells = {t: (f.mean_reward.mean(), *_interval_or_point(f.mean_reward))
                 for t, f in ceiling.groupby("task")}
        parts += [(f"decoder {TASK_LABELS.get(t, t)}",
                   _above(*cells[t][1:], SUCCESS_REWARD) if t in cells else "fails")
                  for t in ROBOT_TASKS]
        notes.append("decoder on the robot: " + ", ".join(
            f"{TASK_LABELS.get(t, t)} {_n(v[0])} {_ci(*v[1:])}" for t, v in cells.items()))
        evidence.append(src.evidence("robot_tasks", "diagnosis.csv", ceiling.index))
    complete = ceiling is not None and not ceiling.empty and bool(pairs)
    if pairs:
        parts += [(f"policy {_label(src, p[0], p[1])}",
                   _within(*p[3][1:], TRANSFER_TOLERANCE)) for p in pairs]
        notes.append(f"sim-trained minus robot-trained policy, margin ±{TRANSFER_TOLERANCE:g}"
                     f"{_spans(p[4] for p in pairs)}: " + _pair_notes(src, pairs, _diff_text))
        evidence += _pair_evidence(src, pairs)
    verdict = _verdict((s for _, s in parts), complete)
    held = sum(s == "holds" for _, s in parts)
    where = ({"reproduced": "all measured", "not reproduced": "none measured"}.get(verdict)
             or f"{held} of {len(parts)} parts hold")
    return _row(claim, verdict, f"{where} ({'; '.join(notes)})", evidence)


def claim_behaviour_layer(src: Sources) -> dict[str, str]:
    """Sec. III-B and IV-B: the behaviour layer is what makes learning data-efficient (the paper
    argues it, never shows it).

    Rule, on ``reaching/evaluation.csv``, novel targets, continuous reward: faithful TRPO over
    the decoder's 5-D latent space against the ``no_behavior`` variant (the same TRPO over the
    140-D trajectory space, same budget). ``reproduced`` if the t interval of their difference,
    paired by trial, lies above 0, ``not reproduced`` if below, else ``inconclusive``; ``not
    measured`` without both.
    """
    claim = "The behaviour layer is what makes learning data-efficient"
    evaluation = src.read("reaching", "evaluation.csv")
    if evaluation is None:
        return _row(claim, "not measured", "none measured (no reaching/evaluation.csv)", [])
    rows = evaluation[(evaluation.algorithm == "trpo") & (evaluation.targets == "novel")
                      & (evaluation.reward_type == "continuous")
                      & (evaluation.eval_reward == "continuous")]
    diff = _difference(rows, {"variant": "no_behavior"}, {"variant": "faithful"},
                       "mean_reward", "trial")
    if diff is None:
        return _row(claim, "not measured", "none measured (no faithful and no_behavior TRPO "
                    "rows)", [src.evidence("reaching", "evaluation.csv")])
    verdict = _verdict([_above(diff[1], diff[2], 0.0)])
    means = rows.groupby("variant").mean_reward.mean()
    protocol = src.config("reaching")
    budget = (f", {protocol['n_iterations']} x {protocol['n_episodes']} episodes"
              if {"n_iterations", "n_episodes"} <= set(protocol) else "")
    where = {"reproduced": "all measured", "not reproduced": "none measured"}.get(
        verdict, "inconclusive")
    return _row(claim, verdict,
                f"{where} (novel targets, continuous reward{budget}: TRPO with g_b "
                f"{_n(means['faithful'])}, 140-D TRPO {_n(means['no_behavior'])}, difference "
                f"{_signed(diff[0])} {_ci(*diff[1:])})",
                [src.evidence("reaching", "table1.csv", _table1_rows(src)),
                 src.evidence("reaching", "evaluation.csv")])


def _table1_rows(src: Sources) -> list[int]:
    """The Table I rows of faithful and no_behavior TRPO, novel targets, continuous reward."""
    table = src.read("reaching", "table1.csv")
    if table is None:
        return []
    return list(table[(table.algorithm == "trpo") & (table.targets == "novel")
                      & (table.reward_type == "continuous") & (table.eval_reward == "continuous")
                      & table.variant.isin(["faithful", "no_behavior"])].index)


#: the claims, in the paper's order
CLAIMS: tuple[Callable[[Sources], dict[str, str]], ...] = (
    claim_trpo_fastest, claim_table1_trpo, claim_robot_learns, claim_known_distractors,
    claim_unknown_distractors, claim_sim_transfer, claim_behaviour_layer)


# ------------------------------------------------------------------------------------ public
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


__all__ = ["CLAIMS", "COLUMNS", "VERDICTS", "claims", "read_claims", "results_root",
           "write_claims"]
