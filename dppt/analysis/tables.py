"""The result tables as a reader compares them: our value (with its interval) beside the paper's.

Used by the notebooks and by ``reports/index.html``, so both show the same numbers. Each
function takes the tidy table a stage wrote (``results/<stage>/*.csv``) and returns a small
DataFrame of formatted strings, with the paper's layout where the paper has a table.
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

TARGETS = ("training", "novel")
REWARDS = ("continuous", "discrete")
CONDITIONS = ("none", "known", "unknown", "benchmark")  #: benchmark: beyond the paper
TASK_NAMES = {"throw": "ball throwing", "grasp": "grasping"}  #: the paper's row order


def _number(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.{digits}f}"


def _interval(mean: float, low: float, high: float) -> str:
    if any(isinstance(v, float) and math.isnan(v) for v in (low, high)):
        return _number(mean)
    return f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def table1_beside_paper(table1: pd.DataFrame, references: pd.DataFrame | None = None
                        ) -> pd.DataFrame:
    """Table I: rows algorithm (variant), columns (targets, reward) x (ours, paper).

    "ours" is the mean over trials of the deterministic policy's mean reward, with its t
    95 % interval, each policy scored with the reward it was trained with (the paper's reading).
    ``references`` (``results/reaching/references.csv``) adds its reference rows (the untrained
    policy, the decoder's ceiling), mean over trials, to read the policies against.
    """
    main = table1[table1.eval_reward == table1.reward_type]
    columns = pd.MultiIndex.from_tuples(
        [(f"{t} targets", r, who) for t in TARGETS for r in REWARDS for who in ("ours", "paper")])
    rows, index = [], []
    for (algorithm, variant), frame in main.groupby(["algorithm", "variant"], sort=False):
        row = []
        for t in TARGETS:
            for r in REWARDS:
                hit = frame[(frame.targets == t) & (frame.reward_type == r)]
                if hit.empty:
                    row += ["", ""]
                    continue
                h = hit.iloc[0]
                row += [_interval(h.mean_reward, h.ci_low, h.ci_high), _number(h.paper)]
        rows.append(row)
        index.append(algorithm.upper() + ("" if variant == "faithful" else f" ({variant})"))
    if references is not None:
        means = references.groupby(["reference", "targets", "eval_reward"], sort=False)[
            "mean_reward"].mean()
        for name in references.reference.unique():
            rows.append([cell for t in TARGETS for r in REWARDS
                         for cell in (_number(means.get((name, t, r))), "")])
            index.append(f"reference: {name.replace('_', ' ')}")
    return pd.DataFrame(rows, index=pd.Index(index, name="algorithm"), columns=columns)


def table2_beside_paper(table2: pd.DataFrame) -> pd.DataFrame:
    """Table II: rows task (regime, policy search, perception, training world), columns
    distractors x (ours, paper). The whole-region rows come first, then the paper regime's
    (object within ±3 cm); within a regime faithful TRPO's rows, then the plus searches'.

    "ours" is the mean reward of the deterministic policy over attempts and seeds, with the
    t 95 % interval over seeds when there are several seeds (± std of the attempts when
    there is one).
    """
    columns = pd.MultiIndex.from_tuples(
        [(c, who) for c in CONDITIONS for who in ("ours", "paper")], names=["distractors", ""])
    order = {t: i for i, t in enumerate(TASK_NAMES)}
    rows, index = [], []
    if "regime" not in table2:
        table2 = table2.assign(regime="whole_region")
    if "policy_search" not in table2:
        table2 = table2.assign(policy_search="trpo")
    regimes = {r: i for i, r in enumerate(dict.fromkeys(table2.regime))}
    searches = {r: i for i, r in enumerate(dict.fromkeys(table2.policy_search))}
    groups = table2.groupby(["regime", "policy_search", "task", "perception_variant",
                             "trained_in"], sort=False)
    for (regime, search, task, variant, world), frame in sorted(
            groups, key=lambda g: (regimes[g[0][0]], searches[g[0][1]], order.get(g[0][2], 9))):
        row = []
        for condition in CONDITIONS:
            hit = frame[frame.distractors == condition]
            if hit.empty:
                row += ["", ""]
                continue
            h = hit.iloc[0]
            ours = (_interval(h.mean_reward, h.ci_low, h.ci_high) if h.n_seeds > 1
                    else f"{h.mean_reward:.2f} ± {h.at['std']:.2f}")
            row += [ours, _number(h.paper)]
        rows.append(row)
        notes = [n for n, default in ((f"{regime.replace('_', ' ')} regime",
                                       "whole region regime"),
                                      (search, "trpo"),
                                      (f"{variant} perception", "paper perception"),
                                      (f"trained in {world}", "trained in robot"))
                 if n != default]
        index.append(TASK_NAMES.get(task, task) + (f" ({', '.join(notes)})" if notes else ""))
    return pd.DataFrame(rows, index=pd.Index(index, name="task"), columns=columns)


def efficiency_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """Attempts to the paper's Table II score on the whole region, per task and policy search
    (``efficiency_summary.csv``): ``> max`` where the runs' budget does not reach it."""
    rows, index = [], []
    for r in summary.itertuples():
        reached = (f"{int(r.attempts_to_paper)}" if pd.notna(r.attempts_to_paper)
                   else f"> {int(r.max_attempts)}")
        rows.append([_number(r.paper), reached, f"{r.seeds_reaching} of {r.n_seeds}",
                     *(_interval(*(getattr(r, f"{name}{end}", math.nan)
                                   for end in ("", "_ci_low", "_ci_high")))
                       for name in ("at_180", "final"))])
        index.append(f"{TASK_NAMES.get(r.task, r.task)}, {r.policy_search}")
    return pd.DataFrame(rows, index=pd.Index(index, name="task, policy search"),
                        columns=["paper's score", "attempts to reach it (mean of seeds)",
                                 "seeds reaching it", "score at 180 attempts [t 95 %]",
                                 "score at the largest budget [t 95 %]"])


def diagnosis_summary(diagnosis: pd.DataFrame) -> pd.DataFrame:
    """Which layer limits Table II: behaviour ceiling and oracle-state TRPO, mean [seed range]."""
    from dppt.experiments.robot_diagnostics import summary

    frame = summary(diagnosis)
    cell = [f"{m:.2f}" + (f" [{lo:.2f}, {hi:.2f}]" if n > 1 else "")
            for m, lo, hi, n in frame[["mean_reward", "seed_min", "seed_max", "n_seeds"]]
            .itertuples(index=False)]
    return pd.DataFrame({"task": frame.task.map(lambda t: TASK_NAMES.get(t, t)),
                         "layer": frame.layer, "measurement": frame.detail,
                         "mean reward": cell,
                         "success rate": frame.success_rate.map(lambda v: f"{v:.2f}")}
                        ).set_index(["task", "layer"])


def behavior_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """Behaviour VAE quality: reconstruction, validity and coverage of decoded prior samples."""
    names = {"recon_tool_error_cm_median": "reconstruction tool error, median (cm)",
             "prior_valid_fraction": "prior samples within limits (fraction)",
             "coverage_cm_median": "coverage of training outcomes, median (cm)",
             "coverage_cm_p90": "coverage of training outcomes, p90 (cm)",
             "zero_latent_offset_cm": "g_b(0)'s outcome to the region's centre (cm)",
             "prior_in_region_fraction": "prior outcomes inside the task region (fraction)",
             "zero_latent_offset_cm_robot": "the same on the robot: g_b(0)'s offset (cm)",
             "prior_in_region_fraction_robot": "the same on the robot: prior inside (fraction)",
             "prior_hit_or_close_fraction": "prior throws hitting or landing close (fraction)",
             "active_units": "active latent units (of 5)",
             "n_trajectories": "training trajectories", "train_seconds": "training seconds"}
    frame = summary.set_index("behavior")[[c for c in names if c in summary]]
    return frame.rename(columns=names).T.map(lambda v: _fmt(v))


def perception_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """f_p's object localisation (linear read-out, median cm) per distractor condition."""
    names = {**{f"error_cm_{c}": f"median error, {c} distractors (cm)" for c in CONDITIONS},
             **{f"error_cm_p90_{c}": f"p90 error, {c} distractors (cm)" for c in CONDITIONS},
             **{f"share_over_3cm_{c}": f"share of errors > 3 cm, {c} distractors"
                for c in CONDITIONS},
             "recon_loss_none": "reconstruction MSE (no distractors)",
             "n_train_images": "training images", "precision": "training precision",
             "dataset_seconds": "dataset seconds", "train_seconds": "training seconds"}
    frame = summary.set_index("variant")[[c for c in names if c in summary]]
    return frame.rename(columns=names).T.map(lambda v: _fmt(v))


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"
    return str(value)


def _pm(cell: Any) -> str:
    """``mean ± half-width`` of a cell with a t interval (the mean alone without one)."""
    if cell is None:
        return ""
    if math.isnan(cell.ci_low):
        return _number(cell.mean_reward)
    return f"{cell.mean_reward:.2f} ± {(cell.ci_high - cell.ci_low) / 2:.2f}"


def regimes_robot_summary(robot: pd.DataFrame) -> pd.DataFrame:
    """The robot regime map (``results/regimes/robot.csv``): seed-mean reward ± t 95 %
    half-width of the deterministic policy per task and placement (rows) and step size x
    attempts (columns)."""
    from dppt.experiments.regimes import PAPER_ROBOT, PLACEMENT_LABELS, cells

    table = cells(robot).set_index(["task", "placement", "max_kl", "attempts"])
    kls, budgets = sorted(set(robot.max_kl)), sorted(set(robot.attempts))
    columns = pd.MultiIndex.from_tuples([(f"KL {k:g}", f"{b} attempts") for k in kls
                                         for b in budgets])
    rows, index = [], []
    for task in (t for t in TASK_NAMES if t in set(robot.task)):
        for placement in (p for p in PLACEMENT_LABELS if p in set(robot.placement)):
            rows.append([_pm(table.loc[(task, placement, k, b)]
                             if (task, placement, k, b) in table.index else None)
                         for k in kls for b in budgets])
            index.append((f"{TASK_NAMES[task]} (paper {PAPER_ROBOT[task]:.2f})",
                          PLACEMENT_LABELS[placement]))
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["task",
                                                                          "placement"]),
                        columns=columns)


def regimes_reaching_summary(reach: pd.DataFrame) -> pd.DataFrame:
    """The reaching regime map (``results/regimes/reaching.csv``): Table I's TRPO, trial-mean
    continuous reward on novel targets (± t 95 % half-width) and on training targets per
    distinct training targets x step size."""
    from dppt.experiments.regimes import PAPER_REACHING, reaching_cells

    kls = sorted(set(reach.max_kl))
    novel = reaching_cells(reach).set_index(["n_targets", "max_kl"])
    training = reach.groupby(["n_targets", "max_kl"])["training_continuous"].mean()
    columns = pd.MultiIndex.from_tuples([(f"KL {k:g}", t) for k in kls
                                         for t in ("novel", "training")])
    rows = [[v for k in kls for v in (_pm(novel.loc[(n, k)]), _number(training.loc[(n, k)]))]
            for n in sorted(set(reach.n_targets))]
    return pd.DataFrame(rows, index=pd.Index([str(n) for n in sorted(set(reach.n_targets))],
                                             name=f"training targets (paper novel: "
                                                  f"{PAPER_REACHING:.2f})"),
                        columns=columns)


SHORT = {"training targets": "training", "novel targets": "novel", "continuous": "cont.",
         "discrete": "disc."}


def markdown(frame: pd.DataFrame) -> str:
    """A DataFrame of strings (index and possibly two-level columns) as a Markdown table."""
    columns = [" ".join(SHORT.get(str(p), str(p)) for p in c if str(p))
               if isinstance(c, tuple) else str(c) for c in frame.columns]
    index_name = " / ".join(str(n) for n in frame.index.names if n) or ""
    rows = [[index_name, *columns], ["---"] * (len(columns) + 1)]
    for label, values in zip(frame.index, frame.itertuples(index=False), strict=True):
        label = " · ".join(str(p) for p in label if str(p)) if isinstance(label, tuple) \
            else str(label)
        rows.append([label, *("" if pd.isna(v) else str(v) for v in values)])
    return "\n".join("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |"
                     for row in rows) + "\n"
