"""The robot-task stage (notebook ``robot_tasks``): Table II's runs, the data-efficiency runs and
the layer diagnosis, with the observation store filled once before them
(:mod:`dppt.experiments.robot_tasks`, :mod:`~dppt.experiments.robot_diagnostics`;
docs/robot-tasks.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import pandas as pd

from dppt.behavior.model import load_behavior
from dppt.experiments import figures, observations, robot_diagnostics, robot_tasks
from dppt.perception.model import cached_stem, load_perception
from dppt.reproduce.stages.base import Stage, StageOutput, base_provenance, pre_work, trial_code
from dppt.reproduce.stages.models import (
    behavior_spec,
    perception_dependency,
    train_vaes,
    vae_file,
    vae_key,
)
from dppt.reproduce.sweep import SweepResult, Trial


class RobotTasksStage(Stage):
    name, title, notebook = "robot_tasks", "Grasping and throwing: Fig. 7 and Table II", \
        "robot_tasks"
    modules = ("dppt.experiments.robot_tasks", "dppt.perception.model")

    def plan(self, protocol) -> list[Trial]:
        runs = robot_tasks.plan(protocol) if "table2" in protocol.parts else []
        if "efficiency" in protocol.parts:
            runs += robot_tasks.efficiency_plan(protocol)
        diagnosis = (robot_diagnostics.plan(protocol) if "diagnosis" in protocol.parts
                     else [])
        diagnosis_code = trial_code("dppt.experiments.robot_diagnostics", "trpo")
        return ([Trial(self.name, robot_tasks.run, c,
                       code=trial_code("dppt.experiments.robot_tasks", c.policy_search))
                 for c in runs] +
                [Trial(self.name, robot_diagnostics.diagnose, c, code=diagnosis_code)
                 for c in diagnosis])

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        """The VAEs the cache lacks train on ``jobs`` workers (:func:`train_vaes`); then the
        ``f_p`` models train (or load) here, one after another on every core (their float
        sums depend on the thread count, as the perception stage's ``serial`` says)."""
        start = time.perf_counter()
        specs = list(dict.fromkeys(behavior_spec(t.config) for t in trials))
        vaes = train_vaes(self.name, specs, jobs, backend, ray_address, progress)
        for spec in specs:
            load_behavior(spec, progress=progress)
        for variant, profile in dict.fromkeys(
                (t.config.perception_variant, t.config.perception_profile) for t in trials
                if isinstance(t.config, robot_tasks.RunConfig)):
            load_perception(variant, profile, progress)
        return {"models": {"vaes_trained": vaes["trained"],
                           "seconds": round(time.perf_counter() - start, 3)}}

    def dependencies(self, trials):
        checkpoints, perception = {}, {}
        for t in trials:
            c, spec = t.config, behavior_spec(t.config)
            if spec not in checkpoints:
                checkpoints[spec] = vae_key(spec)
            if isinstance(c, robot_tasks.RunConfig) and c.perception_variant not in perception:
                perception[c.perception_variant] = perception_dependency(
                    c.perception_variant, c.perception_profile)
        trials = [replace(t, deps={"vae": checkpoints[behavior_spec(t.config)]} | (
            {"perception": perception[t.config.perception_variant]}
            if isinstance(t.config, robot_tasks.RunConfig) else {})) for t in trials]
        return trials, {"behavior_checkpoints": {s.behavior: k for s, k in checkpoints.items()},
                        "perception": perception}

    def precompute(self, trials, jobs, backend, ray_address=None, progress=False):
        """Render each scene the unfinished runs observe once and encode it once per ``f_p``
        (:func:`dppt.experiments.observations.fill`); the runs then read the states."""
        configs = [t.config for t in trials if isinstance(t.config, robot_tasks.RunConfig)
                   and not t.path.exists()]
        needs = observations.missing(observations.fill_needs(
            robot_tasks.observation_needs(configs)))
        jobs_ = observations.plan_fill(needs, max(1, -(-len(needs) // (4 * jobs))))
        start, renders = time.perf_counter(), 0
        fills = [Trial("observations", observations.run_fill, job) for job in jobs_]
        for result in pre_work(fills, f"{self.name} observations", "job", jobs, backend,
                               ray_address, progress):
            observations.store_entries(result["entries"])
            renders += result["renders"]
        return {"observations": {"batches": len(needs), "renders": renders,
                                 "seconds": round(time.perf_counter() - start, 3),
                                 "store": observations.usage()}}

    def model_files(self, trials):
        stems: dict[tuple[str, str], Path | None] = {}
        files = []
        for t in trials:
            entry = {"vae": vae_file(t.deps["vae"])}
            if isinstance(t.config, robot_tasks.RunConfig):
                which = (t.config.perception_variant, t.config.perception_profile)
                if which not in stems:
                    stems[which] = cached_stem(*which)
                if stems[which] is not None:
                    entry["perception"] = stems[which].with_suffix(".pt")
            files.append(entry)
        return files

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        every = [r for r in sweep.results if isinstance(r, robot_tasks.RunResult)]
        seconds = [s for r, s in zip(sweep.results, sweep.seconds, strict=True)
                   if isinstance(r, robot_tasks.RunResult)]
        runs = [r for r in every if r.config.part == "table2"]
        efficient = [r for r in every if r.config.part == "efficiency"]
        diagnoses = [r for r in sweep.results if isinstance(r, pd.DataFrame)]
        tables: dict[str, pd.DataFrame] = {}
        if runs:
            curves = pd.concat([r.curves for r in runs], ignore_index=True)
            evaluation = pd.concat([r.evaluation for r in runs], ignore_index=True)
            tables = {"table2": robot_tasks.table2(evaluation), "curves": curves,
                      "evaluation": evaluation}
        if efficient:  # attempts to the paper's score (beyond the paper)
            curve = robot_tasks.efficiency(
                pd.concat([r.evaluation for r in efficient], ignore_index=True))
            tables["efficiency"] = curve
            tables["efficiency_summary"] = robot_tasks.attempts_to_paper(curve)
        if diagnoses:  # which layer limits Table II (dppt.experiments.robot_diagnostics)
            tables["diagnosis"] = pd.concat(diagnoses, ignore_index=True)
        configs = [r.config for r in every]
        provenance = {
            "experiment": "robot tasks (paper Sec. IV-C, Fig. 7, Table II)",
            **base_provenance(self, protocol, sweep), **extra,
            "seeds": sorted({c.seed for c in configs}),
            "runs": [{**asdict(c), "behavior": c.behavior_model.behavior} for c in configs],
            "run_seconds": [round(s, 3) for s in seconds],
            "duration_seconds": observed_duration(sweep, extra),
            "paper_table2": robot_tasks.PAPER_TABLE2,
        }
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        tables, files = output.tables, {}
        if "curves" in tables:
            files[figures.ROBOT_CURVES_PNG] = lambda p: figures.fig7_robot_curves(
                tables["curves"], p, output.protocol.n_attempts)
        if "efficiency" in tables:
            files[figures.EFFICIENCY_PNG] = lambda p: figures.efficiency_curves(
                tables["efficiency"], p)
        return files


def observed_duration(sweep: SweepResult, extra: dict[str, Any]) -> float:
    """A robot stage's wall seconds: training (or loading) its models, rendering the
    observations once, then the trials."""
    return round(sweep.wall_seconds + extra.get("models", {}).get("seconds", 0.0)
                 + extra.get("observations", {}).get("seconds", 0.0), 3)
