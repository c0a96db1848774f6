"""What varies between two honest runs, for ``dppt verify``: the draws of the trained layers and
the seeds (docs/replication.md, *How verify judges a cell*).

- **Draw spreads** (:func:`draw_spreads`): the reference's own measured draws of a layer (the
  draws stage: ``draws/layers.csv`` for the perception and behaviour metrics,
  ``draws/per_draw.csv`` for Table II's headline cells and the draws' own cells). A
  reproduction made in another compute class (:func:`compute_class_of`, another precision or
  instruction set, :mod:`dppt.hardware`) trains *new draws* of its layers, so a cell that
  depends on them is judged by the 95 % prediction interval of one new draw from the reference's
  draws (:func:`dppt.stats.prediction_interval`), not by a fixed tolerance around the one
  reference draw.
- **Seed spreads of thresholded counts** (:func:`binomial_half_width`,
  :func:`crossing_half_width`): the efficiency summary's seeds reaching the paper's score (a
  count over seeds) and its attempts to it (a first crossing of a mean over seeds).
- **The false-alarm rate** (:func:`leave_one_draw_out`): the rule run on the reference's own
  draws, each left out in turn and judged by the interval of the others.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
import pandas as pd

from dppt.stats import LEVEL, prediction_interval


class Side(Protocol):
    """What the spreads read of a side of a verification (:class:`dppt.analysis.verify.Side`)."""

    def table(self, stage: str, name: str) -> pd.DataFrame | None: ...

Key = tuple[tuple[str, Any], ...]
#: output name -> cell key (with its metric) -> the reference's values over its draws
Spreads = dict[str, dict[Key, np.ndarray]]
MIN_DRAWS = 3  #: fewer draws give no spread (a prediction interval from two is t(1) = 12.7 wide)
#: ``draws/layers.csv`` row label -> (verify output, its key column, its key value)
LAYER_ROWS = {"perception (paper)": ("perception", "variant", "paper"),
              "behaviour (grasp)": ("behavior", "behavior", "grasp"),
              "behaviour (throw)": ("behavior", "behavior", "throw")}
#: the Table II row a draws-stage cell is: the committed models are the paper ``f_p`` trained
#: in the robot world (the draws stage's draw 0 is Table II's cell, value for value)
TABLE2_FIXED = (("perception_variant", "paper"), ("trained_in", "robot"))
BOOTSTRAP_SAMPLES = 2000


def _native(value: Any) -> Any:
    value = value.item() if isinstance(value, np.generic) else value
    return int(value) if isinstance(value, float) and value.is_integer() else value


def draw_spreads(side: Side) -> Spreads:
    """The reference's draws of every cell they measure, per verify output (empty without a
    draws stage). Perception and behaviour: each metric of ``layers.csv`` per layer; Table II:
    the mean over seeds of each draw of ``per_draw.csv`` (a draw's seed mean, so the spread
    holds the seed noise too); the draws output: the same values for each of its draws."""
    spreads: Spreads = {}
    layers = side.table("draws", "layers.csv")
    if layers is not None:
        for label, rows in layers.groupby("layer", sort=False):
            if label not in LAYER_ROWS:
                continue
            output, column, value = LAYER_ROWS[label]
            for metric in (c for c in rows if c not in ("layer", "draw")):
                values = pd.to_numeric(rows[metric], errors="coerce").to_numpy(float)
                if np.isfinite(values).sum() >= MIN_DRAWS:
                    spreads.setdefault(output, {})[((column, value), ("metric", metric))] = values
    per_draw = side.table("draws", "per_draw.csv")
    if per_draw is not None:
        for (task, regime, search, distractors), rows in per_draw.groupby(
                ["task", "regime", "policy_search", "distractors"], sort=False):
            values = rows["mean_reward"].to_numpy(float)
            if len(values) < MIN_DRAWS:
                continue
            cell = (("regime", regime), ("task", task), ("distractors", distractors))
            spreads.setdefault("table2", {})[(*cell, *TABLE2_FIXED, ("policy_search", search),
                                              ("metric", "mean_reward"))] = values
            for draw in rows["draw"]:
                spreads.setdefault("draws", {})[(
                    ("task", task), ("regime", regime), ("policy_search", search),
                    ("distractors", distractors), ("draw", _native(draw)),
                    ("metric", "mean_reward"))] = values
    return spreads


def compute_class_of(provenance: dict[str, Any] | None) -> str | None:
    """The compute class a stage ran in (:func:`dppt.hardware.compute_class`): as recorded, or
    for records written before it was, ``device/precision/torch capability``; None when the
    record holds neither."""
    hardware = (provenance or {}).get("hardware") or {}
    if hardware.get("compute"):
        return str(hardware["compute"])
    capability = ((provenance or {}).get("machine") or {}).get("cpu_capability")
    if hardware.get("device") and hardware.get("precision") and capability:
        return f"{hardware['device']}/{hardware['precision']}/{capability}"
    return None


def binomial_half_width(k: float, n: float, level: float = LEVEL) -> float:
    """The 95 % half-width of a count ``k`` of ``n`` (seeds reaching a score): normal, with the
    Agresti–Coull centre ``(k + 2) / (n + 4)`` so that 0 of 10 is not a certainty (NaN
    without a count)."""
    if not (math.isfinite(k) and math.isfinite(n)) or n < 1:
        return math.nan
    from scipy.stats import norm

    p = (k + 2) / (n + 4)
    return float(norm.ppf(0.5 + level / 2) * math.sqrt(n * p * (1 - p)))


def crossing_half_width(runs: pd.DataFrame, target: float, censor: float, per_seed: bool,
                        seed: int = 0, samples: int = BOOTSTRAP_SAMPLES,
                        level: float = LEVEL) -> float:
    """The seed spread of the first budget reaching ``target``: half the central ``level`` range
    of the statistic over ``samples`` resamples of the seeds of ``runs`` (rows ``seed``,
    ``attempts``, ``mean_reward``: a learning curve per seed). The statistic is the summary's
    (:func:`dppt.experiments.robot_tasks.attempts_to_paper`): the first budget at which the mean
    curve over seeds reaches ``target``, or with ``per_seed`` the median over seeds of each
    seed's first budget; ``censor`` where it is never reached (for the median: where any seed
    never is). NaN with fewer than two seeds."""
    curves = runs.pivot_table(index="seed", columns="attempts", values="mean_reward")
    if len(curves) < 2:
        return math.nan
    budgets, curves = curves.columns.to_numpy(float), curves.to_numpy(float)
    draw = np.random.default_rng(seed).integers(0, len(curves), (samples, len(curves)))
    if per_seed:
        reached = curves >= target
        first = np.where(reached.any(1), budgets[reached.argmax(1)], censor)[draw]
        values = np.where((first == censor).any(1), censor, np.median(first, 1))
    else:
        reached = curves[draw].mean(1) >= target
        values = np.where(reached.any(1), budgets[reached.argmax(1)], censor)
    low, high = np.quantile(values, [0.5 - level / 2, 0.5 + level / 2])
    return float(high - low) / 2


def leave_one_draw_out(spreads: Spreads, level: float = LEVEL) -> dict[str, Any]:
    """The draw rule's false alarms on the reference itself: each draw of each cell with at least
    :data:`MIN_DRAWS` draws judged by the ``level`` prediction interval of its other draws
    alone (verify also accepts a cell within its own interval, so its rate is at most this).

    ``{"checks", "outside", "rate", "expected", "cells": [{"output", "cell", "draw", "value",
    "centre", "half_width"}, ...the outside ones]}``. A check of the rule's assumption
    (normal draws), not of its width: with three draws the left-out one is judged by an
    interval from two (t with one degree of freedom), wider than verify's from three.
    """
    checks, outside = 0, []
    for output, cells in spreads.items():
        if output == "draws":  # the same values as Table II's cells, counted once
            continue
        for key, values in cells.items():
            finite = np.flatnonzero(np.isfinite(values))
            if len(finite) < MIN_DRAWS:
                continue
            for i in finite:
                centre, half = prediction_interval(np.delete(values, i), level)
                checks += 1
                if abs(values[i] - centre) > half:
                    outside.append({"output": output, "cell": dict(key), "draw": int(i),
                                    "value": float(values[i]), "centre": centre,
                                    "half_width": half})
    return {"checks": checks, "outside": len(outside),
            "rate": round(len(outside) / checks, 4) if checks else None,
            "expected": round(1 - level, 4), "cells": outside}


def cross_class(reference: Spreads, reproduction: Spreads, level: float = LEVEL
                ) -> dict[str, Any]:
    """Each draw of the reproduction's draws stage judged by the reference's interval for one
    new draw: how often a draw of another compute class falls outside (``{"checks",
    "outside", "rate"}``)."""
    checks = outside = 0
    for output, cells in reference.items():
        if output == "draws":
            continue
        for key, values in cells.items():
            centre, half = prediction_interval(values, level)
            for value in reproduction.get(output, {}).get(key, np.array([])):
                if math.isfinite(value) and math.isfinite(half):
                    checks += 1
                    outside += int(abs(value - centre) > half)
    return {"checks": checks, "outside": outside,
            "rate": round(outside / checks, 4) if checks else None}


__all__ = ["LAYER_ROWS", "MIN_DRAWS", "Spreads", "binomial_half_width", "compute_class_of",
           "cross_class", "crossing_half_width", "draw_spreads", "leave_one_draw_out"]
