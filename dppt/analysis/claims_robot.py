"""The paper's robot-task claims (Sec. IV-C; docs/design.md §8, *Claims table*): the tasks learn
within 180 attempts, known distractors cost nothing, unknown ones cost drastically, and a policy
trained in simulation transfers, each a fixed rule on the measured intervals documented in its
``claim_*`` function.
"""

from __future__ import annotations

from collections.abc import Callable

import pandas as pd

from dppt.analysis.evidence import (
    KNOWN_TOLERANCE,
    PLACEMENT_NAMES,
    SUCCESS_REWARD,
    TASK_LABELS,
    TRANSFER_TOLERANCE,
    UNKNOWN_MIN_DROP,
    UNKNOWN_MIN_NONE,
    Sources,
    _above,
    _attempts,
    _cell,
    _ci,
    _difference,
    _faithful,
    _interval_or_point,
    _label,
    _n,
    _over_draws,
    _paper_robot,
    _regime_name,
    _regimes_of,
    _row,
    _signed,
    _spans,
    _table2,
    _verdict,
    _where,
    _within,
)
from dppt.protocols import ROBOT_TASKS
from dppt.stats import t_interval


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
