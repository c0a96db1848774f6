"""The regime map: in which regime does the paper's claim hold? (beyond the paper; docs/design.md
§8, *Regime map*)

- **Robot tasks** (:func:`robot_runs`; Table II's network, ``robot`` world, no distractors):
  task × placement (``fixed``, ``pm3cm``, ``pm10cm``, ``whole_region``) × TRPO step size ×
  seed. Each run is trained for the largest budget and its deterministic policy scored on the
  same ``n_eval`` fresh scenes after every budget (``budget_factors`` × 15 iterations), which
  gives each budget's score exactly as a run of that length would.
- **Reaching** (:func:`reaching_trials`; Table I's faithful TRPO, continuous reward): distinct
  training targets × step size × trial, scored on the trial's training and novel targets.

All other sizes are the ``robot_tasks`` and ``reaching`` protocols' of the same profile.
Tables: ``robot.csv`` (``ROBOT_COLUMNS``), ``robot_curves.csv``, ``reaching.csv``
(``REACHING_COLUMNS``); :func:`reading` is generated from them; the heatmaps are drawn by
:mod:`dppt.experiments.figures`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from dppt.behavior.model import behavior_model
from dppt.experiments import reaching
from dppt.experiments.robot_tasks import PAPER_TABLE2, RunConfig, RunResult
from dppt.protocols import RegimesProtocol, make_protocol
from dppt.sim.tasks import TASKS as TASK_CLASSES
from dppt.stats import t_interval

ROBOT_COLUMNS = ["task", "placement", "attempts", "max_kl", "seed", "mean_reward",
                 "success_rate"]
REACHING_COLUMNS = ["n_targets", "max_kl", "trial", "novel_continuous", "training_continuous"]
PLACEMENT_LABELS = {"fixed": "fixed", "pm3cm": "±3 cm", "pm10cm": "±10 cm",
                    "whole_region": "whole region"}
TASK_LABELS = {"grasp": "grasping", "throw": "ball throwing"}
#: the paper's scores the maps are read against (Table II no distractors; Table I TRPO novel)
PAPER_ROBOT = {task: values[0] for task, values in PAPER_TABLE2.items()}
PAPER_REACHING = reaching.PAPER_TABLE1["trpo"][2]


def robot_runs(protocol: RegimesProtocol) -> list[RunConfig]:
    """The robot cells: task x placement x step size x seed, one run per budget set."""
    p, tasks = protocol, make_protocol("robot_tasks", protocol.profile)
    budgets = tuple(sorted(f * tasks.n_iterations for f in p.budget_factors))
    return [RunConfig(task, seed, "paper", "robot", budgets[-1], tasks.n_attempts, p.n_eval,
                      behavior_model(TASK_CLASSES[task].behaviour, p.profile), p.profile,
                      max_kl, tasks.baseline, tasks.init_std, placement=placement,
                      regime=placement, eval_iterations=budgets, conditions=("none",))
            for task in p.tasks for placement in p.placements for max_kl in p.max_kls
            for seed in range(p.seeds)]


def reaching_trials(protocol: RegimesProtocol) -> list[reaching.TrialConfig]:
    """The reaching cells: distinct training targets x step size x trial (faithful TRPO)."""
    p, base = protocol, make_protocol("reaching", protocol.profile)
    too_many = [k for k in p.training_targets if not 1 <= k <= base.n_targets]
    if too_many:
        raise ValueError(f"training_targets must be between 1 and the reaching protocol's "
                         f"n_targets ({base.n_targets}), got {too_many}")
    behavior = behavior_model("grasp", p.profile)
    return [reaching.TrialConfig(
        "trpo", "faithful", "continuous", trial, base.seed, base.n_iterations, base.n_episodes,
        base.n_targets, behavior, base.init_std,
        reaching.algorithm_kwargs(replace(base, max_kl=max_kl), "trpo", "faithful"),
        training_targets=None if k == base.n_targets else k)
        for k in p.training_targets for max_kl in p.max_kls
        for trial in range(p.reaching_trials)]


# ---------------------------------------------------------------------------------- tables
def robot_table(runs: list[RunResult]) -> pd.DataFrame:
    """``robot.csv``: the deterministic policy's mean reward and success rate per run and
    budget (no distractors, ``n_eval`` fresh scenes)."""
    rows = []
    for r in runs:
        for attempts, frame in r.evaluation.groupby("attempts"):
            rows.append({"task": r.config.task, "placement": r.config.placement,
                         "attempts": int(attempts), "max_kl": r.config.max_kl,
                         "seed": r.config.seed, "mean_reward": frame.reward.mean(),
                         "success_rate": frame.success.mean()})
    return pd.DataFrame(rows, columns=ROBOT_COLUMNS)


def robot_curves(runs: list[RunResult]) -> pd.DataFrame:
    """``robot_curves.csv``: the stochastic policy's reward per training iteration."""
    return pd.concat([r.curves.drop(columns=["regime", "perception_variant", "trained_in",
                                             "policy_search"])
                      .assign(placement=r.config.placement, max_kl=r.config.max_kl)
                      for r in runs], ignore_index=True)


def reaching_table(results: list[reaching.TrialResult]) -> pd.DataFrame:
    """``reaching.csv``: the deterministic policy's continuous reward on the trial's novel and
    training targets."""
    rows = []
    for r in results:
        scores = r.evaluation[r.evaluation.eval_reward == "continuous"].set_index("targets")
        rows.append({"n_targets": r.config.training_targets or r.config.n_targets,
                     "max_kl": dict(r.config.algo_kwargs)["max_kl"], "trial": r.config.trial,
                     "novel_continuous": scores.loc["novel", "mean_reward"],
                     "training_continuous": scores.loc["training", "mean_reward"]})
    return pd.DataFrame(rows, columns=REACHING_COLUMNS)


def cells(robot: pd.DataFrame) -> pd.DataFrame:
    """Seed means per (task, placement, attempts, max_kl), with the t 95 % interval over seeds
    (``ci_low``, ``ci_high``; docs/design.md §11)."""
    return _cells(robot, ["task", "placement", "attempts", "max_kl"], "mean_reward", "seed")


def reaching_cells(reach: pd.DataFrame) -> pd.DataFrame:
    """Trial means of the novel-target continuous reward per (n_targets, max_kl), with the t
    95 % interval over trials (``mean_reward``, ``ci_low``, ``ci_high``, ``trials``)."""
    return _cells(reach, ["n_targets", "max_kl"], "novel_continuous", "trial")


def _cells(frame: pd.DataFrame, keys: list[str], value: str, unit: str) -> pd.DataFrame:
    rows = []
    for key, group in frame.groupby(keys, sort=False):
        low, high = t_interval(group[value].to_numpy())
        rows.append({**dict(zip(keys, key, strict=True)), "mean_reward": group[value].mean(),
                     "ci_low": low, "ci_high": high, f"{unit}s": group[unit].nunique()}
                    | ({"success_rate": group.success_rate.mean()}
                       if "success_rate" in group else {}))
    return pd.DataFrame(rows)


def _side(cell: pd.Series, paper: float) -> str:
    """Where a cell's interval lies against the paper's value: above, below or across it."""
    return ("above" if cell.ci_low > paper else "below" if cell.ci_high < paper
            else "across")


# --------------------------------------------------------------------------------- reading
def _ci(cell: pd.Series) -> str:
    if np.isnan(cell.ci_low):
        return f"{cell.mean_reward:.2f}"
    return f"{cell.mean_reward:.2f} [{cell.ci_low:.2f}, {cell.ci_high:.2f}]"


def reading(robot: pd.DataFrame | None, reach: pd.DataFrame | None) -> str:
    """A short reading of the maps, generated from the numbers and their t 95 % intervals
    (markdown): a cell is read against the paper's value only where its interval lies above or
    below it."""
    lines = ["# Reading of the regime map", ""]
    if robot is not None and len(robot):
        table = cells(robot)
        smallest, largest = table.attempts.min(), table.attempts.max()
        faithful = min(table.max_kl)
        lines.append(f"Mean [t 95 % interval] over {int(table.seeds.min())} seeds per cell.")
        lines.append("")
        for task in dict.fromkeys(table.task):
            t = table[table.task == task]
            paper = PAPER_ROBOT[task]
            first = t[t.attempts == smallest]
            sides = pd.Series([_side(c, paper) for _, c in first.iterrows()]).value_counts()
            spread = ", ".join(
                f"{PLACEMENT_LABELS[c.placement]} {_ci(c)}"
                for c in (first[(first.placement == p) & (first.max_kl == faithful)].iloc[0]
                          for p in PLACEMENT_LABELS if p in set(first.placement)))
            widest = t[(t.placement == "whole_region") & (t.attempts == largest)]
            lines.append(
                f"- **{TASK_LABELS[task]}** (paper {paper:.2f}), {smallest} attempts, KL "
                f"{faithful:g}: {spread}. The {len(first)} cells at {smallest} attempts against "
                f"the paper's value, by their interval: {sides.get('above', 0)} above, "
                f"{sides.get('across', 0)} across, {sides.get('below', 0)} below. "
                f"With {largest} attempts the whole region gives "
                + ", ".join(f"{_ci(c)} (KL {c.max_kl:g})"
                            for _, c in widest.sort_values("max_kl").iterrows()) + ".")
    if reach is not None and len(reach):
        grid = reaching_cells(reach)
        parts = ", ".join(f"{int(c.n_targets)} targets / KL {c.max_kl:g}: {_ci(c)}"
                          for _, c in grid.sort_values(["n_targets", "max_kl"]).iterrows())
        lines.append(f"- **reaching** (Table I TRPO, novel targets, continuous; paper "
                     f"{PAPER_REACHING:.2f}; mean [t 95 %] over {int(grid.trials.min())} "
                     f"trials): {parts}.")
    return "\n".join(lines) + "\n"


__all__ = ["REACHING_COLUMNS", "ROBOT_COLUMNS", "cells", "reaching_cells", "reaching_table",
           "reaching_trials", "reading", "robot_curves", "robot_runs", "robot_table"]
