"""The compared cells of every output, read from one side (docs/design.md §9, *Verification*).

:data:`OUTPUTS` maps each output (Table I, Table II, the regime map, the data-efficiency
summary, the perception and behaviour metrics, the model-draw and behaviour-model studies) to
its stage, its file and the function that reads its cells, ``{cell key: (value, 95 %
half-width)}`` (:data:`Values`); :func:`verdicts` reads the claims' verdicts.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dppt.analysis.sides import Side
from dppt.analysis.spread import (
    binomial_half_width,
    crossing_half_width,
)
from dppt.stats import t_interval

Key = tuple[tuple[str, Any], ...]

Values = dict[Key, tuple[float, float]]  #: cell key (with its metric) -> (value, half-width)

#: columns of the perception and behaviour summaries that are settings or timings, not results
NOT_COMPARED = frozenset({"n_train_images", "precision", "dataset_seconds", "train_seconds",
                          "n_trajectories", "epochs"})


def _native(value: Any) -> Any:
    """A key value as plain Python: integral floats as int (``180.0`` and ``180`` alike)."""
    value = value.item() if isinstance(value, np.generic) else value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value

def _with_interval(frame: pd.DataFrame | None, keys: list[str], metric: str = "mean_reward"
                   ) -> Values | None:
    """A table's ``metric`` per row, with its half-width ``(ci_high - ci_low) / 2`` (NaN in a
    table without an interval)."""
    if frame is None:
        return None
    halves = ((frame["ci_high"] - frame["ci_low"]) / 2 if {"ci_low", "ci_high"} <= set(frame)
              else pd.Series(math.nan, index=frame.index))
    return {(*((k, _native(row[k])) for k in keys), ("metric", metric)):
            (float(row[metric]), float(half)) for (_, row), half in zip(frame.iterrows(), halves,
                                                                      strict=True)}


def _grouped(frame: pd.DataFrame, keys: list[str], metrics: list[str], prefix: Key = ()
             ) -> Values:
    """The mean over rows (seeds, trials) per ``keys`` of each metric, with its t half-width."""
    values: Values = {}
    for group, rows in frame.groupby(keys, sort=False):
        group = group if isinstance(group, tuple) else (group,)
        for metric in metrics:
            low, high = t_interval(rows[metric].to_numpy())
            values[(*prefix, *((k, _native(v)) for k, v in zip(keys, group, strict=True)),
                    ("metric", metric))] = (float(rows[metric].mean()), (high - low) / 2)
    return values


def table1(side: Side) -> Values | None:
    """Table I: ``mean_reward`` per (algorithm, variant, reward_type, targets, eval_reward)."""
    return _with_interval(side.table("reaching", "table1.csv"),
                          ["algorithm", "variant", "reward_type", "targets", "eval_reward"])


def table2(side: Side) -> Values | None:
    """Table II: ``mean_reward`` per (regime, task, distractors, perception_variant,
    trained_in, policy_search) (the columns a table has of these)."""
    frame = side.table("robot_tasks", "table2.csv")
    keys = ["regime", "task", "distractors", "perception_variant", "trained_in",
            "policy_search"]
    return None if frame is None else _with_interval(frame, [k for k in keys if k in frame])


def draws(side: Side) -> Values | None:
    """The model-draw study: ``mean_reward`` per (task, regime, policy_search, distractors,
    draw), each with its t interval over seeds (``per_draw.csv``)."""
    return _with_interval(side.table("draws", "per_draw.csv"),
                          ["task", "regime", "policy_search", "distractors", "draw"])


def regimes(side: Side) -> Values | None:
    """The regime map: robot ``mean_reward`` per (task, placement, attempts, max_kl) over seeds
    and reaching rewards (every column but the keys and ``trial``) per (n_targets, max_kl)
    over trials, each with its t interval (:func:`dppt.stats.t_interval`)."""
    robot, reaching = side.table("regimes", "robot.csv"), side.table("regimes", "reaching.csv")
    if robot is None and reaching is None:
        return None
    values: Values = {}
    if robot is not None:
        values |= _grouped(robot, ["task", "placement", "attempts", "max_kl"], ["mean_reward"],
                           (("map", "robot"),))
    if reaching is not None:
        keys = ["n_targets", "max_kl"]
        metrics = [c for c in reaching if c not in (*keys, "trial")]
        values |= _grouped(reaching, keys, metrics, (("map", "reaching"),))
    return values


#: efficiency-summary columns that are settings, not results
EFFICIENCY_SETTINGS = frozenset({"paper", "n_seeds", "max_attempts"})


#: summary columns whose interval over seeds ``efficiency.csv`` gives, and at which budget
BUDGETS: dict[str, Callable[[pd.Series], Any]] = {
    "at_180": lambda mean: 180, "best_mean_reward": lambda mean: mean.idxmax(),
    "final": lambda mean: mean.index.max()}


def efficiency(side: Side) -> Values | None:
    """The data-efficiency summary per (task, policy_search), each result column a cell with its
    spread over seeds: mean rewards (``at_180``, ``best_mean_reward``, ``final``) with the
    summary's ``<column>_ci_low``/``_ci_high`` where it has them, else the t interval at that
    budget over the seeds of ``efficiency.csv``; the seeds reaching the paper's score with the
    binomial half-width of a count over seeds (:func:`dppt.analysis.spread.binomial_half_width`);
    the attempts to it (``attempts_to_paper``, ``median_seed_attempts``) with a bootstrap over
    the seeds of ``efficiency.csv`` (:func:`dppt.analysis.spread.crossing_half_width`; never
    reached counts as one evaluation interval past the budget). Without ``efficiency.csv``,
    the attempts fall back to :func:`tolerance`."""
    summary = side.table("robot_tasks", "efficiency_summary.csv")
    if summary is None:
        return None
    curve = side.table("robot_tasks", "efficiency.csv")
    metrics = [c for c in summary if c not in ("task", "policy_search", *EFFICIENCY_SETTINGS)
               and not c.endswith(("_ci_low", "_ci_high"))
               and pd.api.types.is_numeric_dtype(summary[c])]
    values: Values = {}
    for _, row in summary.iterrows():
        task, search = row["task"], row["policy_search"]
        runs = None if curve is None else curve[(curve.task == task)
                                                & (curve.policy_search == search)]
        for metric in metrics:
            value = float(row[metric])
            if f"{metric}_ci_low" in summary and f"{metric}_ci_high" in summary:
                half = (row[f"{metric}_ci_high"] - row[f"{metric}_ci_low"]) / 2
            elif metric == "seeds_reaching" and "n_seeds" in summary:
                half = binomial_half_width(float(row[metric]), float(row["n_seeds"]))
            elif metric in CROSSINGS and runs is not None and not runs.empty and "paper" in row:
                step = float(np.diff(np.unique(runs.attempts)).min()) if runs.attempts.nunique(
                    ) > 1 else float(runs.attempts.max())
                censor = float(runs.attempts.max()) + step
                half = crossing_half_width(runs, float(row["paper"]), censor,
                                           per_seed=metric == "median_seed_attempts")
                value = censor if math.isnan(value) else value
            else:
                half = _half_at(runs, BUDGETS.get(metric))
            values[(("task", task), ("policy_search", search), ("metric", metric))] = (
                value, float(half))
    return values


#: outputs whose cells depend on a trained layer's draw: in another compute class, a cell of
#: these without a draw spread is marked :data:`NO_SPREAD`
LAYERED = frozenset({"table2", "efficiency", "perception", "behavior", "draws"})

#: summary columns that are a first crossing of the paper's score (a bootstrap over seeds)
CROSSINGS = ("attempts_to_paper", "median_seed_attempts")


def _half_at(runs: pd.DataFrame | None, budget: Callable[[pd.Series], Any] | None) -> float:
    """The t half-width over seeds of the mean reward at the budget ``budget`` picks from the
    mean curve (NaN without runs, a budget or that budget among them)."""
    if runs is None or budget is None or runs.empty:
        return math.nan
    at = budget(runs.groupby("attempts").mean_reward.mean())
    low, high = t_interval(runs[runs.attempts == at].mean_reward.to_numpy())
    return (high - low) / 2


def _metrics(frame: pd.DataFrame | None, key: str) -> Values | None:
    """Every numeric result column of a summary per ``key`` row, without an interval."""
    if frame is None:
        return None
    columns = [c for c in frame if c != key and c not in NOT_COMPARED
               and pd.api.types.is_numeric_dtype(frame[c])]
    return {((key, _native(row[key])), ("metric", c)): (float(row[c]), math.nan)
            for _, row in frame.iterrows() for c in columns}


def perception(side: Side) -> Values | None:
    """Perception: read-out errors (cm), shares over 3 cm, reconstruction loss per variant."""
    return _metrics(side.table("perception", "summary.csv"), "variant")


def behavior(side: Side) -> Values | None:
    """Behaviour: reconstruction and coverage (cm), prior fractions, active units per VAE."""
    return _metrics(side.table("behavior", "summary.csv"), "behavior")


def behavior_study(side: Side) -> Values | None:
    """The behaviour-model study: each model's reaching ``mean_reward`` per (model, algorithm,
    reward_type, targets) with its t interval over trials (``scores.csv``), and the reaching
    factors' novel-target means per (region_area, init_std) with theirs."""
    scores = side.table("behavior_study", "scores.csv")
    factors = side.table("behavior_study", "factors_summary.csv")
    if scores is None and factors is None:
        return None
    values: Values = {}
    if scores is not None:
        values |= _with_interval(scores, ["model", "algorithm", "reward_type", "targets"]) or {}
    if factors is not None:
        values |= _with_interval(factors, ["region_area", "init_std"], "novel_reward") or {}
    return values


#: output name -> (the stage it comes from, where its cells are, how a side's are read)
OUTPUTS: dict[str, tuple[str, str, Callable[[Side], Values | None]]] = {
    "table1": ("reaching", "reaching/table1.csv", table1),
    "table2": ("robot_tasks", "robot_tasks/table2.csv", table2),
    "regimes": ("regimes", "regimes/robot.csv, regimes/reaching.csv", regimes),
    "efficiency": ("robot_tasks", "robot_tasks/efficiency_summary.csv", efficiency),
    "perception": ("perception", "perception/summary.csv", perception),
    "behavior": ("behavior", "behavior/summary.csv", behavior),
    "draws": ("draws", "draws/per_draw.csv", draws),
    "behavior_study": ("behavior_study", "behavior_study/scores.csv, "
                       "behavior_study/factors_summary.csv", behavior_study),
}


CLAIM_STAGES = ("reaching", "robot_tasks", "regimes")  #: the stages the claims are read from


def verdicts(side: Side) -> dict[str, str] | None:
    """Each claim's verdict: ``<results>/claims.csv``, else computed from the stage folders
    (:func:`dppt.analysis.claims.claims`), None when neither is possible."""
    data = side.read(None, "claims.csv")
    if data is not None:
        frame = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False)
        if not {"claim", "verdict"} <= set(frame):
            return None
    elif side.rev is None and all(s in side.stage_dirs for s in CLAIM_STAGES):
        from dppt.analysis.claims import claims

        anchor = side.results or Path(side.stage_dirs["reaching"]).parent
        frame = claims(anchor, side.stage_dirs)
    else:
        return None
    return dict(zip(frame["claim"], frame["verdict"], strict=True))
