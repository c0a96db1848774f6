"""The model-draw study: Table II's headline runs on independent training draws of the layers.

A trained layer is one draw of a random process: its networks' initialisation and minibatch
order, and on another machine its float rounding. The study (docs/design.md §11, *Model draws*)
trains ``draws`` training draws of the paper perception model and of both behaviour VAEs on
their protocols' datasets (draw 0 is each layer's reference model), measures each draw's layer
metrics, and repeats Table II's headline runs (the paper perception, trained on the robot, every
distractor condition) on each draw with the same seeds, hence the same scenes. Draw ``d``'s runs
use perception draw ``d`` and behaviour draw ``d`` together.

- :func:`run_configs`: the runs; draw 0's are Table II's own (the same configs and cache keys);
- :func:`layer_protocols`: the behaviour and perception protocols of each draw;
- :func:`seed_table`, :func:`spread`: per cell the draws x seeds table of seed means and its
  two-way decomposition (:func:`dppt.stats.crossed_components`);
- :func:`reading`, generated from the numbers (the figure: :mod:`dppt.experiments.figures`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from dppt.behavior.model import behavior_model
from dppt.experiments import robot_tasks
from dppt.experiments.robot_tasks import PAPER_TABLE2, RunConfig, RunResult
from dppt.protocols import (
    DRAW_SEED_STRIDE,
    BehaviorProtocol,
    DrawsProtocol,
    PerceptionProtocol,
    make_protocol,
)
from dppt.sim.tasks import DISTRACTOR_FAMILIES
from dppt.sim.tasks import TASKS as TASK_CLASSES
from dppt.stats import crossed_components, t_interval

CELL = ["task", "regime", "policy_search", "distractors"]
TASK_LABELS = {"grasp": "grasping", "throw": "ball throwing"}
REGIME_LABELS = {"whole_region": "whole region", "paper": "paper regime (±3 cm)"}
#: a draw effect is *detected* where the F test of no draw effect gives p below this
DETECTION_P = 0.05


def layer_protocols(protocol: DrawsProtocol, draw: int
                    ) -> tuple[BehaviorProtocol, PerceptionProtocol]:
    """The behaviour and perception protocols of training draw ``draw`` (draw 0: the
    profile's own)."""
    return (make_protocol("behavior", protocol.profile, draw=draw),
            make_protocol("perception", protocol.profile, draw=draw))


def draw_of(config: Any) -> int:
    """The training draw of a run's models, or of a layer trial's model
    (:class:`~dppt.behavior.results.BehaviorTrial`, :class:`~dppt.perception.results.
    PerceptionTrial`)."""
    if isinstance(config, RunConfig):
        return getattr(config.perception_profile, "draw", 0)
    if hasattr(config, "protocol"):  # a perception trial
        return config.protocol.draw
    return (config.model.vae.seed - config.model.seed) // DRAW_SEED_STRIDE


def run_configs(protocol: DrawsProtocol) -> list[RunConfig]:
    """Draw x Table II's headline runs (policy search x regime x task x seed; paper
    perception, trained on the robot); the sizes of a run are the ``robot_tasks`` protocol's."""
    p = protocol
    table2 = make_protocol("robot_tasks", p.profile, parts=["table2"], seeds=p.seeds,
                           tasks=list(p.tasks),
                           regimes=list(p.regimes), perception_variants=["paper"],
                           trained_in=["robot"], policy_searches=list(p.policy_searches))
    base = robot_tasks.plan(table2)
    configs = []
    for draw in range(p.draws):
        behavior, perception = layer_protocols(p, draw)
        models = {t: behavior_model(TASK_CLASSES[t].behaviour, behavior) for t in p.tasks}
        # draw 0 keeps Table II's configs (the perception named by its profile): the same runs
        configs += [c if draw == 0 else
                    replace(c, behavior=models[c.task], perception_profile=perception)
                    for c in base]
    return configs


def runs_table(runs: list[RunResult]) -> pd.DataFrame:
    """One row per (draw, cell, seed): the deterministic policy's mean reward over its
    attempts."""
    frames = []
    for run in runs:
        e = run.evaluation
        seed_means = (e.groupby(["task", "regime", "policy_search", "distractors"], sort=False)
                      .agg(mean_reward=("reward", "mean"), success_rate=("success", "mean"))
                      .reset_index())
        frames.append(seed_means.assign(draw=draw_of(run.config), seed=run.config.seed))
    table = pd.concat(frames, ignore_index=True)
    return table[["draw", *CELL, "seed", "mean_reward", "success_rate"]]


def seed_table(runs: pd.DataFrame, cell: tuple) -> np.ndarray:
    """``[draw, seed]`` mean rewards of one cell (``runs_table`` rows)."""
    frame = runs[(runs[CELL] == pd.Series(cell, index=CELL)).all(axis=1)]
    return frame.pivot(index="draw", columns="seed", values="mean_reward").sort_index() \
        .to_numpy(dtype=float)


def per_draw(runs: pd.DataFrame) -> pd.DataFrame:
    """Per cell and draw: the mean over seeds and its t 95 % interval (Table II's interval)."""
    rows = []
    for key, frame in runs.groupby([*CELL, "draw"], sort=False):
        low, high = t_interval(frame.mean_reward.to_numpy())
        rows.append({**dict(zip([*CELL, "draw"], key, strict=True)),
                     "mean_reward": frame.mean_reward.mean(), "ci_low": low, "ci_high": high,
                     "n_seeds": len(frame)})
    return pd.DataFrame(rows)


def paper_value(task: str, distractors: str, search: str) -> float:
    """The paper's Table II value of a cell (NaN: no such row in the paper)."""
    if search != "trpo" or distractors not in DISTRACTOR_FAMILIES:
        return float("nan")
    return PAPER_TABLE2[task][DISTRACTOR_FAMILIES.index(distractors)]


def spread(runs: pd.DataFrame) -> pd.DataFrame:
    """Per cell: the between-draw against the between-seed spread, and intervals.

    ``seed_sd``: the pooled within-draw standard deviation over seeds; ``seed_half_width``: the
    mean half-width of one draw's t interval (what Table II shows); ``draw_sd``: the
    between-draw standard deviation (:func:`dppt.stats.crossed_components`); ``draw_p``: its F
    test; ``ci_low``/``ci_high``: the interval of the cell's mean over new draws and new seeds;
    ``width_ratio``: its half-width over ``seed_half_width``.
    """
    rows = []
    draws = per_draw(runs)
    for cell, _ in runs.groupby(CELL, sort=False):
        table = seed_table(runs, cell)
        if table.shape[0] < 2 or table.shape[1] < 2 or np.isnan(table).any():
            continue
        c = crossed_components(table)
        mine = draws[(draws[CELL] == pd.Series(cell, index=CELL)).all(axis=1)]
        seed_half = float(((mine.ci_high - mine.ci_low) / 2).mean())
        rows.append({**dict(zip(CELL, cell, strict=True)), "draws": table.shape[0],
                     "seeds": table.shape[1], "mean_reward": c.mean,
                     "draw_means": " ".join(f"{m:.3f}" for m in table.mean(axis=1)),
                     "seed_sd": c.seed_sd, "seed_half_width": seed_half, "draw_sd": c.draw_sd,
                     "draw_p": c.draw_p, "draw_detected": bool(c.draw_p < DETECTION_P),
                     "ci_low": c.low, "ci_high": c.high, "df": c.df,
                     "width_ratio": (c.high - c.low) / 2 / seed_half if seed_half else np.nan,
                     "paper": paper_value(cell[0], cell[3], cell[2])})
    return pd.DataFrame(rows)


def layers_table(records: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per (layer, draw): the layer's metrics (``layer`` grasp / throw / perception)."""
    rows = []
    for r in records:
        if "variant" in r:  # a perception record
            errors, p90 = r.get("position_error_cm", {}), r.get("position_error_p90_cm", {})
            rows.append({"layer": f"perception ({r['variant']})", "draw": r["draw"],
                         **{f"error_cm_{c}": errors.get(c) for c in errors},
                         **{f"error_cm_p90_{c}": p90.get(c) for c in p90}})
        else:
            rows.append({"layer": f"behaviour ({r['behavior']})", "draw": r["draw"],
                         **{m: r.get(m) for m in ("recon_tool_error_cm_median",
                                                  "recon_tool_error_cm_p90", "coverage_cm_median",
                                                  "coverage_cm_p90", "prior_valid_fraction",
                                                  "prior_hit_fraction", "active_units")}})
    return pd.DataFrame(rows).sort_values(["layer", "draw"], kind="stable").reset_index(drop=True)


def _interval(low: float, high: float) -> str:
    return f"[{low:.2f}, {high:.2f}]"


def reading(table: pd.DataFrame, layers: pd.DataFrame) -> str:
    """A short reading generated from the numbers (markdown)."""
    lines = ["# Reading of the model-draw study", ""]
    if len(table):
        none = table[table.distractors == "none"]
        draws, seeds = int(table.draws.iloc[0]), int(table.seeds.iloc[0])
        detected = table[table.draw_detected]
        lines += [
            f"{draws} training draws of the paper f_p and of both VAEs x {seeds} seeds per "
            "cell, every draw on the same seeds and scenes. Per cell: the draws' means, the "
            "between-draw sd against the between-seed sd, and the interval of the mean over new "
            "draws and new seeds against one draw's t interval (Table II's).", "",
            f"A draw effect is detected (F test, p < {DETECTION_P}) in {len(detected)} of "
            f"{len(table)} cells ({int(none.draw_detected.sum())} of {len(none)} without "
            "distractors). Median between-draw sd "
            f"{table.draw_sd.median():.3f} against a median between-seed sd "
            f"{table.seed_sd.median():.3f}; the interval over draws and seeds is "
            f"{table.width_ratio.median():.2f}x as wide as one draw's (median; max "
            f"{table.width_ratio.max():.2f}x).", ""]
        for _, c in none.iterrows():
            lines.append(
                f"- **{TASK_LABELS.get(c.task, c.task)}, {REGIME_LABELS.get(c.regime, c.regime)}"
                f", {c.policy_search}** (no distractors): draws {c.draw_means.replace(' ', ', ')};"
                f" draw sd {c.draw_sd:.3f}, seed sd {c.seed_sd:.3f} (p = {c.draw_p:.2g}); "
                f"over draws and seeds {c.mean_reward:.2f} {_interval(c.ci_low, c.ci_high)}"
                + (f", paper {c.paper:.2f}" if np.isfinite(c.paper) else "") + ".")
    if len(layers):
        lines += ["", "Layer metrics per draw (draw 0 is the reference model):", ""]
        for layer, frame in layers.groupby("layer", sort=False):
            metric = ("error_cm_none" if layer.startswith("perception")
                      else "recon_tool_error_cm_median")
            if metric in frame:
                values = ", ".join(f"{v:.2f}" for v in frame[metric])
                lines.append(f"- {layer}: `{metric}` {values} cm")
    return "\n".join(lines) + "\n"


__all__ = ["CELL", "DETECTION_P", "draw_of", "layer_protocols", "layers_table", "per_draw",
           "reading", "run_configs", "runs_table", "seed_table", "spread"]
