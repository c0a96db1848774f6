"""The paper's claims (Sec. IV), each with a verdict computed from the measured results.

:func:`claims` reads the stage outputs under a results folder (``reaching/``, ``robot_tasks/``,
``regimes/``) and returns one row per claim, in the paper's order, with the columns

* ``claim``: the claim, in a few words;
* ``verdict``: ``reproduced``, ``in some regimes``, ``not reproduced``, or ``not measured`` when
  the files it needs are missing (a tiny or partial run);
* ``regime``: where it holds (``all measured``, a named regime, ``none measured``), with the
  numbers the verdict rests on;
* ``evidence``: the files (and rows, as ``#L<line>`` anchors) that show it, ``; ``-separated,
  relative to the folder above ``results`` (the repository root for the reference run).

Each verdict is a rule on the measured numbers, documented in the function that applies it
(``claim_*`` below) and in docs/design.md §8; nothing is typed in by hand. :func:`write_claims`
writes the table to ``<results>/claims.csv``, which the index and the README show.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from dppt.io import write_csv
from dppt.protocols import REWARD_TYPES, ROBOT_TASKS
from dppt.reproduce.runs import read_json

VERDICTS = ("reproduced", "in some regimes", "not reproduced", "not measured")
COLUMNS = ("claim", "verdict", "regime", "evidence")
#: the paper's Table I values for faithful TRPO, continuous reward (used where the table has none)
PAPER_TABLE1 = {"training": 0.57, "novel": 0.55}
TABLE1_TOLERANCE = 0.05  #: |ours - paper| that counts as reaching the paper's value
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

    def path(self, stage: str, name: str) -> Path:
        return Path(self.stage_dirs.get(stage, self.results / stage)) / name

    def read(self, stage: str, name: str) -> pd.DataFrame | None:
        path = self.path(stage, name)
        return pd.read_csv(path) if path.exists() else None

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


def _grade(holds: int, total: int, complete: bool = True) -> str:
    """``reproduced`` if every one of ``total`` parts holds (and nothing is missing), ``in some
    regimes`` if some do, ``not reproduced`` if none does."""
    if holds and holds == total and complete:
        return "reproduced"
    return "in some regimes" if holds else "not reproduced"


def _where(verdict: str, partial: str) -> str:
    """Where a verdict holds: ``all measured``, ``none measured``, or ``partial`` between."""
    return {"reproduced": "all measured", "not reproduced": "none measured"}.get(verdict, partial)


def _regime_verdict(src: Sources, passing: list[str], regimes: list[str], good: int
                    ) -> tuple[str, str]:
    """Verdict and where for a per-regime rule: ``passing`` of ``regimes`` hold for every task;
    ``good`` (task, regime) pairs hold at all (some task in some regime: ``in some regimes``)."""
    verdict = _grade(len(passing), len(regimes)) if passing or not good else "in some regimes"
    return verdict, _where(verdict, ", ".join(_regime_name(src, r) for r in passing)
                           or "some tasks")


# ------------------------------------------------------------------------------ table II rows
def _table2(src: Sources) -> pd.DataFrame | None:
    """``robot_tasks/table2.csv``'s faithful-TRPO rows (the paper's method; the plus policy
    searches are beyond the claims) with a ``regime`` column (``whole_region`` where it has
    none)."""
    table = src.read("robot_tasks", "table2.csv")
    if table is None:
        return None
    if "policy_search" in table:
        table = table[table.policy_search == "trpo"]
    if "regime" not in table:
        table = table.assign(regime="whole_region")
    return table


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


def _scores(cells: Mapping[str, float]) -> str:
    return ", ".join(f"{TASK_LABELS.get(t, t)} {_n(v)}" for t, v in cells.items())


# ------------------------------------------------------------------------------------ claims
def claim_trpo_fastest(src: Sources) -> dict[str, str]:
    """Sec. IV-B, the reaching learning curves (paper Fig. 6, our ``fig5.png``): TRPO learns
    fastest of TRPO, REPS, CEM and VPG.

    Rule, on ``reaching/curves.csv``, faithful variant: per reward type, each algorithm's area
    under its curve is the mean of ``mean_reward`` over iterations and trials. ``reproduced`` if
    TRPO's is the highest for both reward types, ``in some regimes`` if for one, ``not
    reproduced`` if for none; ``not measured`` without the file, TRPO or a second algorithm.
    """
    claim = "TRPO learns fastest of the four algorithms"
    curves = src.read("reaching", "curves.csv")
    if curves is None:
        return _row(claim, "not measured", "none measured (no reaching/curves.csv)", [])
    faithful = curves[curves.variant == "faithful"]
    area = faithful.groupby(["reward_type", "algorithm"]).mean_reward.mean()
    wins, notes = [], []
    for reward in REWARD_TYPES:
        if reward not in area.index.get_level_values(0):
            continue
        scores = area[reward].sort_values(ascending=False)
        if "trpo" not in scores or len(scores) < 2:
            continue
        others = scores.drop("trpo")
        if scores.index[0] == "trpo":
            wins.append(reward)
        notes.append(f"{reward}: TRPO {_n(scores['trpo'])}, best other "
                     f"{others.index[0].upper()} {_n(others.iloc[0])}")
    if not notes:
        return _row(claim, "not measured", "none measured (no TRPO and second algorithm)",
                    [src.evidence("reaching", "curves.csv")])
    verdict = _grade(len(wins), len(REWARD_TYPES))
    where = _where(verdict, "reward " + " and ".join(wins))
    return _row(claim, verdict, f"{where} (faithful variant, mean reward over the curve; "
                f"{'; '.join(notes)})",
                [src.evidence("reaching", "curves.csv"), src.evidence("reaching", "fig5.png")])


def claim_table1_trpo(src: Sources) -> dict[str, str]:
    """Sec. IV-B, Table I: faithful TRPO with the continuous reward reaches 0.57 on the training
    and 0.55 on novel targets.

    Rule, on ``reaching/table1.csv`` (faithful TRPO, trained and scored with the continuous
    reward): ``reproduced`` if, for both target sets, the paper's value lies within our bootstrap
    interval or within 0.05 of our mean. Else ``in some regimes`` if ``regimes/reaching.csv`` has
    a (number of training targets, KL step) cell whose mean ``novel_continuous`` over trials is
    at least the paper's novel value (the best such cell is named), else ``not reproduced``.
    """
    claim = "Table I: TRPO reaches 0.57 / 0.55 (training / novel, continuous)"
    table = src.read("reaching", "table1.csv")
    rows = None if table is None else table[
        (table.algorithm == "trpo") & (table.variant == "faithful")
        & (table.reward_type == "continuous") & (table.eval_reward == "continuous")]
    if rows is None or rows.empty:
        return _row(claim, "not measured", "none measured (no faithful TRPO in Table I)", [])
    matched, notes = 0, []
    for targets in ("training", "novel"):
        hit = _cell(rows, targets=targets)
        if hit is None:
            continue
        paper = PAPER_TABLE1[targets] if pd.isna(hit.paper) else float(hit.paper)
        matched += bool(hit.ci_low <= paper <= hit.ci_high
                        or abs(hit.mean_reward - paper) <= TABLE1_TOLERANCE)
        notes.append(f"{targets} {_n(hit.mean_reward)} [{_n(hit.ci_low)}, {_n(hit.ci_high)}] "
                     f"vs {_n(paper)}")
    evidence = [src.evidence("reaching", "table1.csv", rows.index)]
    ours = "paper protocol: " + ", ".join(notes)
    if matched == 2:
        return _row(claim, "reproduced", f"all measured ({ours})", evidence)
    grid = src.read("regimes", "reaching.csv")
    if grid is None or grid.empty:
        return _row(claim, "not reproduced", f"none measured ({ours}; regime map not measured)",
                    evidence)
    novel_paper = PAPER_TABLE1["novel"]
    cells = grid.groupby(["n_targets", "max_kl"]).novel_continuous.agg(["mean", "count"])
    good = cells[cells["mean"] >= novel_paper].sort_values("mean", ascending=False)
    evidence.append(src.evidence("regimes", "reaching.csv"))
    if good.empty:
        best = cells["mean"].idxmax()
        return _row(claim, "not reproduced",
                    f"none measured ({ours}; best regime cell: {best[0]} training targets, KL "
                    f"{best[1]:g}, novel {_n(cells.loc[best, 'mean'])})", evidence)
    (n_targets, max_kl), cell = good.index[0], good.iloc[0]
    return _row(claim, "in some regimes",
                f"{n_targets} training targets, KL {max_kl:g}: novel {_n(cell['mean'])} "
                f"({int(cell['count'])} trials; {len(good)} of {len(cells)} cells ≥ "
                f"{_n(novel_paper)}; {ours})", evidence)


def claim_robot_learns(src: Sources) -> dict[str, str]:
    """Sec. IV-C, Table II: both robot tasks learn within 180 attempts (mean reward above 1.0
    without distractors, the paper's 1.13 grasping and 1.58 throwing).

    Rule, on ``robot_tasks/table2.csv`` (paper perception, trained on the robot, no
    distractors): ``reproduced`` if both tasks score above 1.0 in the whole-region regime; ``in
    some regimes`` if both do in the paper's placement regime, or if ``regimes/robot.csv`` has,
    at its smallest budget, a (placement, KL step) cell where both tasks' mean over seeds is
    above 1.0 (the widest such placement is named); else ``not reproduced`` (larger budgets
    where both tasks pass are named in the regime).
    """
    claim = ("The robot tasks learn within 180 attempts: Table II > 1.0 without distractors "
             "for both tasks")
    table, grid = _table2(src), src.read("regimes", "robot.csv")
    rows = None if table is None else _paper_robot(table)
    rows = rows[rows.distractors == "none"] if rows is not None else None
    if (rows is None or rows.empty) and (grid is None or grid.empty):
        return _row(claim, "not measured", "none measured (no Table II, no regime map)", [])
    evidence, notes, passing = [], [], []
    if rows is not None and not rows.empty:
        evidence.append(src.evidence("robot_tasks", "table2.csv", rows.index))
        for regime in _regimes_of(rows):
            here = rows[rows.regime == regime].set_index("task").mean_reward
            cells = {t: here[t] for t in ROBOT_TASKS if t in here}
            notes.append(f"{_regime_name(src, regime)}: {_scores(cells)}")
            if len(cells) == len(ROBOT_TASKS) and all(v > SUCCESS_REWARD for v in cells.values()):
                passing.append(regime)
    attempts = _attempts(src)
    if "whole_region" in passing:
        return _row(claim, "reproduced", f"all measured (whole region{attempts}; "
                    f"{'; '.join(notes)})", evidence)
    if "paper" in passing:
        return _row(claim, "in some regimes", f"{_regime_name(src, 'paper')}{attempts} "
                    f"({'; '.join(notes)})", evidence)
    found, larger = None, []
    if grid is not None and not grid.empty:
        evidence.append(src.evidence("regimes", "robot.csv"))
        means = grid.groupby(["attempts", "placement", "max_kl", "task"]).mean_reward.mean()
        smallest = min(grid.attempts)
        width = {p: i for i, p in enumerate(PLACEMENT_NAMES)}
        for (budget, placement, max_kl), cell in means.groupby(level=[0, 1, 2]):
            scores = cell.droplevel([0, 1, 2])
            if not all(t in scores and scores[t] > SUCCESS_REWARD for t in ROBOT_TASKS):
                continue
            key = (width.get(placement, -1), -max_kl)
            label = (f"placement {PLACEMENT_NAMES.get(placement, placement)}, KL {max_kl:g}, "
                     f"{budget} attempts ({_scores(scores.to_dict())})")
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
    budget = f" at{attempts[1:]}" if attempts else ""
    return _row(claim, "not reproduced", f"none measured{budget}"
                + (f" ({'; '.join(notes)})" if notes else ""), evidence)


def _paired(src: Sources, compare: str, trained_in: str = "robot",
            against: str = "none") -> list[tuple[str, str, pd.Series, pd.Series]]:
    """(regime, task, reference row, compared row) for every regime and task of Table II
    (paper perception) that has both ``against`` and ``compare`` (distractor conditions of the
    robot-trained policy, or ``compare="sim"``: the sim-trained policy without distractors)."""
    table = _table2(src)
    if table is None:
        return []
    pairs = []
    robot = _paper_robot(table)
    other = _paper_robot(table, "sim") if compare == "sim" else robot
    for regime in _regimes_of(table):
        for task in ROBOT_TASKS:
            ref = _cell(robot, regime=regime, task=task, distractors=against)
            hit = _cell(other, regime=regime, task=task,
                        distractors=against if compare == "sim" else compare)
            if ref is not None and hit is not None:
                pairs.append((regime, task, ref, hit))
    return pairs


def _by_regime(src: Sources, pairs: list, holds: Callable, describe: Callable
               ) -> tuple[list[str], list[str], int]:
    """Regimes where the rule holds for every task, notes per regime, and the count of
    (regime, task) pairs that hold."""
    regimes = list(dict.fromkeys(p[0] for p in pairs))
    passing, notes, good = [], [], 0
    for regime in regimes:
        mine = [p for p in pairs if p[0] == regime]
        ok = [holds(p) for p in mine]
        good += sum(ok)
        if len(mine) == len(ROBOT_TASKS) and all(ok):
            passing.append(regime)
        notes.append(f"{_regime_name(src, regime)}: " + ", ".join(
            f"{TASK_LABELS.get(p[1], p[1])} {describe(p)}" for p in mine))
    return passing, notes, good


def _pair_evidence(src: Sources, pairs: list) -> list[str]:
    rows = [r.name for p in pairs for r in (p[2], p[3])]
    return [src.evidence("robot_tasks", "table2.csv", rows)] if rows else []


def claim_known_distractors(src: Sources) -> dict[str, str]:
    """Sec. IV-C, Table II: known distractors cost nothing (paper: 1.11 against 1.13 grasping,
    1.58 against 1.58 throwing).

    Rule, on ``robot_tasks/table2.csv`` (paper perception, trained on the robot), per task and
    placement regime where the task learned (``none > 0.5``; two failing policies agree
    trivially): known and no distractors agree if ``|known - none| <= 0.15`` or their
    bootstrap intervals overlap. ``reproduced`` if they agree for both tasks in every regime
    present, ``in some regimes`` if in some regime or for some task, else ``not reproduced``.
    """
    claim = "Known distractors cost nothing"
    pairs = [p for p in _paired(src, "known") if p[2].mean_reward > UNKNOWN_MIN_NONE]
    if not pairs:  # two policies that both fail agree trivially: that measures nothing
        return _row(claim, "not measured", "none measured (no Table II with known distractors "
                    f"for a task above {UNKNOWN_MIN_NONE} without distractors)", [])

    def holds(p: tuple) -> bool:
        _, _, none, known = p
        return bool(abs(known.mean_reward - none.mean_reward) <= KNOWN_TOLERANCE
                    or (known.ci_low <= none.ci_high and none.ci_low <= known.ci_high))

    passing, notes, good = _by_regime(
        src, pairs, holds, lambda p: _signed(p[3].mean_reward - p[2].mean_reward))
    verdict, where = _regime_verdict(src, passing, list(dict.fromkeys(p[0] for p in pairs)),
                                     good)
    return _row(claim, verdict, f"{where} (known minus none: {'; '.join(notes)})",
                _pair_evidence(src, pairs))


def claim_unknown_distractors(src: Sources) -> dict[str, str]:
    """Sec. IV-C, Table II: unknown distractors cost drastically (paper: -47 % throwing, 1.58 to
    0.83; -46 % grasping, 1.13 to 0.61).

    Rule, on ``robot_tasks/table2.csv`` (paper perception, trained on the robot): the relative
    drop ``(none - unknown) / none`` is measured only for a task and regime where the task
    learned (``none > 0.5``). A regime supports the claim if both tasks are measured there and
    both drop by at least 25 %. ``reproduced`` if every regime with a measured task supports
    it, ``in some regimes`` if some regime does or some measured task drops by 25 %, ``not
    reproduced`` if no measured task does, ``not measured`` if no task learned anywhere.
    """
    claim = "Unknown distractors cost drastically (paper: −47 % throwing, −46 % grasping)"
    pairs = _paired(src, "unknown")
    learned = [p for p in pairs if p[2].mean_reward > UNKNOWN_MIN_NONE]
    if not learned:
        scores = "; ".join(_by_regime(src, pairs, lambda p: False,
                                      lambda p: _n(p[2].mean_reward))[1])
        return _row(claim, "not measured",
                    f"none measured (no task above {UNKNOWN_MIN_NONE} without distractors"
                    + (f": {scores})" if scores else ")"), _pair_evidence(src, pairs))

    def drop(p: tuple) -> float:
        return (p[2].mean_reward - p[3].mean_reward) / p[2].mean_reward

    passing, notes, good = _by_regime(
        src, learned, lambda p: drop(p) >= UNKNOWN_MIN_DROP, lambda p: f"{-drop(p):+.0%}")
    verdict, where = _regime_verdict(src, passing, list(dict.fromkeys(p[0] for p in learned)),
                                     good)
    return _row(claim, verdict, f"{where} (unknown vs none, where none > {UNKNOWN_MIN_NONE}: "
                f"{'; '.join(notes)})", _pair_evidence(src, learned))


def claim_sim_transfer(src: Sources) -> dict[str, str]:
    """Sec. III-B: behaviour trained in simulation transfers to the robot.

    Two parts. (a) The decoder, trained on simulated trajectories, acts well on the robot: in
    ``robot_tasks/diagnosis.csv`` the behaviour ceiling chosen by robot executions ("best of N
    prior samples, chosen by robot executions"), mean over its rows, is at least 1.0, per task.
    (b) A policy trained in ``sim`` and run on the robot does about as well as one trained on the
    robot: in ``robot_tasks/table2.csv`` (paper perception, no distractors) ``|sim - robot| <=
    0.2``, per task and placement regime where the robot-trained policy learned (``none >
    0.5``; two failing policies agree trivially). ``reproduced`` if (a) holds for both tasks and (b)
    for both tasks in every regime with sim-trained rows, ``in some regimes`` if some of these
    hold (or one part is not measured and the other holds), ``not reproduced`` if none does,
    ``not measured`` without either part.
    """
    claim = "Behaviour trained in simulation transfers to the robot"
    diagnosis = src.read("robot_tasks", "diagnosis.csv")
    ceiling = None if diagnosis is None else diagnosis[
        (diagnosis.layer == "behaviour")
        & diagnosis.detail.str.contains("chosen by robot executions", regex=False)]
    pairs = [p for p in _paired(src, "sim") if p[2].mean_reward > UNKNOWN_MIN_NONE]
    if (ceiling is None or ceiling.empty) and not pairs:
        return _row(claim, "not measured", "none measured (no behaviour ceiling, no sim-trained "
                    "policy)", [])
    parts, good, notes, evidence = 0, 0, [], []
    if ceiling is not None and not ceiling.empty:
        means = ceiling.groupby("task").mean_reward.mean()
        cells = {t: means[t] for t in ROBOT_TASKS if t in means}
        parts += len(ROBOT_TASKS)
        good += sum(v >= SUCCESS_REWARD for v in cells.values())
        notes.append(f"decoder on the robot: {_scores(cells)}")
        evidence.append(src.evidence("robot_tasks", "diagnosis.csv", ceiling.index))
    complete = ceiling is not None and not ceiling.empty and bool(pairs)
    if pairs:
        regimes = list(dict.fromkeys(p[0] for p in pairs))
        parts += len(regimes) * len(ROBOT_TASKS)
        good += sum(abs(p[3].mean_reward - p[2].mean_reward) <= TRANSFER_TOLERANCE
                    for p in pairs)
        _, policy, _ = _by_regime(src, pairs, lambda p: True,
                                     lambda p: _signed(p[3].mean_reward - p[2].mean_reward))
        notes.append("sim-trained minus robot-trained policy: " + "; ".join(policy))
        evidence += _pair_evidence(src, pairs)
    verdict = _grade(good, parts, complete)
    where = _where(verdict, f"{good} of {parts} parts")
    return _row(claim, verdict, f"{where} ({'; '.join(notes)})", evidence)


def claim_behaviour_layer(src: Sources) -> dict[str, str]:
    """Sec. III-B and IV-B: the behaviour layer is what makes learning data-efficient (the paper
    argues it, never shows it).

    Rule, on ``reaching/table1.csv``, novel targets, continuous reward: faithful TRPO over the
    decoder's 5-D latent space against the ``no_behavior`` variant (the same TRPO over the 140-D
    trajectory space, same budget). ``reproduced`` if TRPO's bootstrap interval lies entirely
    above no_behavior's (``ci_low > ci_high``), else ``not reproduced``; ``not measured``
    without both rows.
    """
    claim = "The behaviour layer is what makes learning data-efficient"
    table = src.read("reaching", "table1.csv")
    if table is None:
        return _row(claim, "not measured", "none measured (no reaching/table1.csv)", [])
    rows = table[(table.algorithm == "trpo") & (table.targets == "novel")
                 & (table.reward_type == "continuous") & (table.eval_reward == "continuous")]
    ours, flat = _cell(rows, variant="faithful"), _cell(rows, variant="no_behavior")
    if ours is None or flat is None:
        return _row(claim, "not measured", "none measured (no faithful and no_behavior TRPO "
                    "rows)", [src.evidence("reaching", "table1.csv", rows.index)])
    verdict = "reproduced" if ours.ci_low > flat.ci_high else "not reproduced"
    where = "all measured" if verdict == "reproduced" else "none measured"
    protocol = src.config("reaching")
    budget = (f", {protocol['n_iterations']} x {protocol['n_episodes']} episodes"
              if {"n_iterations", "n_episodes"} <= set(protocol) else "")
    return _row(claim, verdict,
                f"{where} (novel targets, continuous reward{budget}: TRPO with g_b "
                f"{_n(ours.mean_reward)} [{_n(ours.ci_low)}, {_n(ours.ci_high)}], 140-D TRPO "
                f"{_n(flat.mean_reward)} [{_n(flat.ci_low)}, {_n(flat.ci_high)}])",
                [src.evidence("reaching", "table1.csv", [ours.name, flat.name])])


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
