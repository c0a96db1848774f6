"""The regime map: in which regime does the paper's claim hold? (beyond the paper; design.md §8)

The paper reports one configuration per experiment and leaves open factors that turn out to
decide its results: how widely the object is placed on the table, how many distinct targets the
reaching policy trains on, the TRPO step size and the budget. This module measures them:

- **robot tasks** (Table II's network: ``f_p`` → ``π'`` → ``g_b``, robot world, no distractors):
  placement {fixed, ±3 cm, ±10 cm, whole region} × TRPO step size × seed, each run trained for
  the largest budget and its deterministic policy evaluated on the same fresh scenes after
  every budget (180, 360 and 720 attempts at the paper's sizes): one run gives the three
  budgets' scores, exactly as three runs of those lengths would (:func:`robot_runs`);
- **reaching** (Table I's TRPO, continuous reward): distinct training targets {1, 5, 25} × step
  size × trial, scored on the trial's training targets and on its 25 novel targets
  (:func:`reaching_trials`).

All other sizes are those of the ``robot_tasks`` and ``reaching`` protocols of the same profile.
Outputs (:func:`write_outputs`): ``robot.csv`` (one row per task, placement, budget, step size
and seed), ``robot_curves.csv`` (the stochastic policy's reward per iteration), ``reaching.csv``,
``robot_heatmap.png`` and ``reaching_heatmap.png`` (the paper's value marked) and ``reading.md``,
a short reading generated from the numbers.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dppt.behavior.model import behavior_model
from dppt.experiments import reaching
from dppt.experiments.robot_tasks import PAPER_TABLE2, RunConfig, RunResult
from dppt.io import atomic_write
from dppt.protocols import RegimesProtocol, make_protocol
from dppt.sim.tasks import TASKS as TASK_CLASSES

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
    """Seed means per (task, placement, attempts, max_kl)."""
    keys = ["task", "placement", "attempts", "max_kl"]
    return robot.groupby(keys, sort=False).agg(
        mean_reward=("mean_reward", "mean"), success_rate=("success_rate", "mean"),
        seeds=("seed", "nunique")).reset_index()


# --------------------------------------------------------------------------------- figures
def _heatmap(ax, values: np.ndarray, rows: list[str], columns: list[str], paper: float,
             title: str, vmin: float, vmax: float):
    """One annotated heatmap panel; cells at or above the paper's value are outlined."""
    from matplotlib.patches import Rectangle

    image = ax.imshow(values, cmap="viridis", vmin=vmin, vmax=vmax, aspect="auto")
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            v = values[i, j]
            if np.isnan(v):
                continue
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=8,
                    color="black" if v > vmin + 0.6 * (vmax - vmin) else "white",
                    fontweight="bold" if v >= paper else "normal")
            if v >= paper:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="red",
                                       lw=2))
    ax.set_xticks(range(len(columns)), columns, fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_title(title, fontsize=9)
    return image


def robot_heatmap(robot: pd.DataFrame, path: Path) -> Path:
    """Mean reward (seed mean) per placement x budget, one panel per task and step size; red
    outline: at or above the paper's Table II value (marked on the colour bar)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = cells(robot)
    tasks, kls = list(dict.fromkeys(table.task)), sorted(set(table.max_kl))
    placements = [p for p in PLACEMENT_LABELS if p in set(table.placement)]
    budgets = sorted(set(table.attempts))
    fig, axes = plt.subplots(len(tasks), len(kls), figsize=(3.2 * len(kls) + 1.8,
                                                            2.4 * len(tasks) + 0.4),
                             squeeze=False, constrained_layout=True)
    for i, task in enumerate(tasks):
        for j, kl in enumerate(kls):
            frame = table[(table.task == task) & (table.max_kl == kl)]
            grid = frame.pivot(index="placement", columns="attempts", values="mean_reward")
            grid = grid.reindex(index=placements, columns=budgets)
            image = _heatmap(axes[i, j], grid.to_numpy(dtype=float),
                             [PLACEMENT_LABELS[p] for p in placements], [str(b) for b in budgets],
                             PAPER_ROBOT[task], f"{TASK_LABELS[task]}, KL {kl:g}", -1.0, 2.0)
            axes[i, j].set_xlabel("attempts", fontsize=8)
            if j:
                axes[i, j].set_yticklabels([])
        bar = fig.colorbar(image, ax=axes[i].tolist(), fraction=0.04)
        bar.ax.axhline(PAPER_ROBOT[task], color="red", lw=2)
        bar.set_label(f"mean reward (paper: {PAPER_ROBOT[task]:.2f})", fontsize=8)
    fig.suptitle("Regime map: full network, robot world, no distractors (deterministic policy)",
                 fontsize=9)
    atomic_write(path, lambda p: fig.savefig(p, dpi=100, format="png"))
    plt.close(fig)
    return path


def reaching_heatmap(table: pd.DataFrame, path: Path) -> Path:
    """Table I's TRPO, novel targets, continuous: trial mean per distinct training targets x
    step size; red outline: at or above the paper's 0.55."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = table.groupby(["n_targets", "max_kl"])["novel_continuous"].mean().unstack()
    fig, ax = plt.subplots(figsize=(4.2, 2.8))
    image = _heatmap(ax, grid.to_numpy(dtype=float), [str(k) for k in grid.index],
                     [f"KL {kl:g}" for kl in grid.columns], PAPER_REACHING,
                     "Reaching (Table I TRPO), novel targets, continuous", -0.5, 1.0)
    ax.set_ylabel("distinct training targets", fontsize=8)
    bar = fig.colorbar(image, ax=ax)
    bar.ax.axhline(PAPER_REACHING, color="red", lw=2)
    bar.set_label(f"mean reward (paper: {PAPER_REACHING:.2f})", fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=100, format="png"))
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------- reading
def _cell(table: pd.DataFrame, **where: Any) -> float:
    mask = np.ones(len(table), bool)
    for name, value in where.items():
        mask &= table[name].to_numpy() == value
    values = table.loc[mask, "mean_reward"]
    return float(values.mean()) if len(values) else float("nan")


def reading(robot: pd.DataFrame | None, reach: pd.DataFrame | None) -> str:
    """A short reading of the maps, generated from the numbers (markdown)."""
    lines = ["# Reading of the regime map", ""]
    if robot is not None and len(robot):
        table = cells(robot)
        smallest, largest = table.attempts.min(), table.attempts.max()
        faithful = min(table.max_kl)
        for task in dict.fromkeys(table.task):
            t = table[table.task == task]
            paper = PAPER_ROBOT[task]
            best = t[t.attempts == smallest].sort_values("mean_reward").iloc[-1]
            reached = t[(t.attempts == smallest) & (t.mean_reward >= paper)]
            spread = ", ".join(
                f"{PLACEMENT_LABELS[p]} "
                f"{_cell(t, placement=p, attempts=smallest, max_kl=faithful):.2f}"
                for p in PLACEMENT_LABELS if p in set(t.placement))
            lines.append(
                f"- **{TASK_LABELS[task]}** (paper {paper:.2f}), {smallest} attempts, KL "
                f"{faithful:g}: {spread}. Best cell at {smallest} attempts: "
                f"{PLACEMENT_LABELS[best.placement]}, KL {best.max_kl:g}, "
                f"{best.mean_reward:.2f}; {len(reached)} of {len(t[t.attempts == smallest])} "
                f"cells at {smallest} attempts reach the paper's value. With {largest} attempts "
                f"the whole region gives "
                + ", ".join(f"{_cell(t, placement='whole_region', attempts=largest, max_kl=k):.2f}"
                            f" (KL {k:g})" for k in sorted(set(t.max_kl))) + ".")
    if reach is not None and len(reach):
        grid = reach.groupby(["n_targets", "max_kl"])["novel_continuous"].mean()
        parts = ", ".join(f"{k} targets / KL {kl:g}: {v:.2f}" for (k, kl), v in grid.items())
        lines.append(f"- **reaching** (Table I TRPO, novel targets, continuous; paper "
                     f"{PAPER_REACHING:.2f}): {parts}.")
    return "\n".join(lines) + "\n"


def write_outputs(out: Path, tables: dict[str, pd.DataFrame]) -> list[Path]:
    """The figures and ``reading.md`` of the stage's tables (the CSVs are written by it)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    robot, reach = tables.get("robot"), tables.get("reaching")
    if robot is not None and len(robot):
        paths.append(robot_heatmap(robot, out / "robot_heatmap.png"))
    if reach is not None and len(reach):
        paths.append(reaching_heatmap(reach, out / "reaching_heatmap.png"))
    text = reading(robot, reach)
    paths.append(atomic_write(out / "reading.md", lambda p: p.write_text(text)))
    return paths


__all__ = ["REACHING_COLUMNS", "ROBOT_COLUMNS", "cells", "reaching_table", "reaching_trials",
           "reading", "robot_curves", "robot_runs", "robot_table", "write_outputs"]
