"""The four stages of the reproduction, each as independent trials plus an assembly step.

- ``behavior``: one trial per behaviour VAE (grasp, throw): train or load, evaluate, draw
  (``train_and_report``) → ``<b>.json``, ``<b>_reconstructions.png``, ``<b>_traversal.png``,
  ``summary.csv``;
- ``perception``: one trial per dataset variant (paper, robust): train or load f_p, evaluate,
  draw Fig. 7 (``train_perception``) → ``<v>.json``, ``<v>_features.png``, ``<v>_dataset.png``,
  ``summary.csv``;
- ``reaching``: one trial per (algorithm, variant, reward type, trial)
  (:func:`dppt.experiments.reaching.run_trial`) plus one for Table I's reference rows →
  ``curves.csv``, ``evaluation.csv``, ``table1.csv``, ``table1.md``, ``references.csv``,
  ``targets.csv``, ``fig5.png``, ``fig5_extended.png``;
- ``robot_tasks``: one trial per (task, seed, perception variant, training world)
  (:func:`dppt.experiments.robot_tasks.run`) → ``curves.csv``, ``evaluation.csv``,
  ``table2.csv``, ``fig6.png``.

Every stage also writes ``provenance.json`` (commit, profile, options, machine, how many trials
were cached, compute and wall seconds, and the *sweep key*: a hash of all trial keys). Tables are
assembled from the per-trial results in plan order, so they do not depend on the order in which
trials finished, on ``jobs`` or on the backend. A stage whose trials were all cached and whose
outputs already carry the same sweep key is not rewritten (re-running a notebook after
``dppt reproduce`` leaves the committed results and their timings alone).

The behaviour and perception trials write their figures into a temporary folder and return the
files' bytes, so a finished trial holds its whole output and the results folder is written only
by the assembly. The models trials load (the VAEs, the spatial autoencoders) are trained or
loaded in the driver before trials are dispatched (:meth:`Stage.prepare`), so parallel workers
only load them, and their cache keys become part of the trial keys (``Trial.deps``).
"""

from __future__ import annotations

import importlib
import importlib.util
import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

from dppt.io import (
    atomic_write,
    config_hash,
    git_commit,
    library_versions,
    machine,
    write_csv,
    write_json,
)
from dppt.reproduce.sweep import SweepResult, Trial

PROFILES = ("tiny", "quick", "paper")
#: library progress bars inside trials: only for in-process runs (set by ``run_stage``)
LIBRARY_PROGRESS = {"enabled": False}


@dataclass
class StageOutput:
    """What a stage's assembly produced: tables (DataFrames), files to write, provenance."""

    stage: str
    tables: dict[str, pd.DataFrame]
    provenance: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)
    payload: Any = None  #: stage-specific (e.g. the frames reaching's writer takes)
    sweep: SweepResult | None = None  #: the trials behind it (set by ``run_stage``)


class Stage:
    """A stage: validated plan of trials, shared-model warm-up, assembly and writing."""

    name: str = ""
    title: str = ""
    notebook: str = ""
    modules: tuple[str, ...] = ()  #: modules the stage needs (a missing one: stage unavailable)
    options: tuple[str, ...] = ()  #: keyword options of :meth:`plan` besides the profile

    def missing(self) -> str | None:
        """Why the stage cannot run in this checkout (a module still being built), or None."""
        for module in self.modules:
            try:
                found = importlib.util.find_spec(module) is not None
            except ModuleNotFoundError:
                found = False
            if not found:
                return f"{module} is not available yet"
        return None

    def check_options(self, options: dict[str, Any]) -> None:
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for stage {self.name!r}: allowed "
                             f"{self.options}")

    def plan(self, profile: str, **options: Any) -> list[Trial]:
        raise NotImplementedError

    def prepare(self, trials: list[Trial], options: dict[str, Any]
                ) -> tuple[list[Trial], dict[str, Any]]:
        """Train (or load) the models the trials load, in this process, before they run.

        Returns the trials with their ``deps`` (those models' cache keys) and provenance extras.
        """
        return trials, {}

    def assemble(self, sweep: SweepResult, profile: str, options: dict[str, Any],
                 extra: dict[str, Any]) -> StageOutput:
        raise NotImplementedError

    def write(self, output: StageOutput, out: Path) -> list[Path]:
        """Write the stage's outputs under ``out`` (each file atomically, provenance last)."""
        paths = [atomic_write(out / name, lambda p, d=data: p.write_bytes(d))
                 for name, data in output.files.items()]
        paths += [write_csv(out / f"{name}.csv", table) for name, table in output.tables.items()]
        paths.append(write_json(out / "provenance.json", output.provenance))
        return paths

    def expected_files(self, output: StageOutput) -> list[str]:
        return [*output.files, *(f"{n}.csv" for n in output.tables), "provenance.json"]


def _check_profile(profile: Any) -> str:
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
    return profile


def _names(param: str, values: Any, allowed: Sequence[str]) -> tuple[str, ...]:
    """Validate a list of names (None: all of ``allowed``), in ``allowed``'s order."""
    if values is None:
        return tuple(allowed)
    if isinstance(values, str):
        values = [values]
    if not isinstance(values, list | tuple) or not values:
        raise ValueError(f"{param} must be a non-empty list of {tuple(allowed)}, got {values!r}")
    bad = [v for v in values if v not in allowed]
    if bad:
        raise ValueError(f"{param} must be among {tuple(allowed)}, got {bad}")
    return tuple(a for a in allowed if a in values)


def base_provenance(stage: Stage, profile: str, options: dict[str, Any], sweep: SweepResult
                    ) -> dict[str, Any]:
    """Provenance every stage records: commit, profile, machine and the sweep's bookkeeping."""
    return {
        "stage": stage.name,
        "git_commit": git_commit(),
        "profile": profile,
        "options": options,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine(),
        "sweep": {"key": sweep_key(sweep.trials), "trials": len(sweep.trials),
                  "cached": sweep.cached, "ran": sweep.ran,
                  "compute_seconds": round(sum(sweep.seconds), 3),
                  "wall_seconds": round(sweep.wall_seconds, 3)},
    }


def sweep_key(trials: Sequence[Trial]) -> str:
    """A hash of the trial keys of a stage run: equal keys, equal tables."""
    return config_hash([t.key for t in trials])


# -------------------------------------------------------------------------------- behaviour
@dataclass(frozen=True)
class BehaviorUnit:
    """One behaviour model to train (cached by ``load_behavior``), evaluate and draw."""

    behavior: str
    profile: str


def _bundle(fn: Any, **kwargs: Any) -> dict[str, Any]:
    """Run ``fn(**kwargs, out=tmp)``; return its record and the bytes of every file it wrote."""
    with tempfile.TemporaryDirectory(prefix="dppt-unit-") as tmp:
        record = fn(**kwargs, out=Path(tmp), progress=LIBRARY_PROGRESS["enabled"])
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}
    return {"record": record, "files": files}


def behavior_trial(unit: BehaviorUnit) -> dict[str, Any]:
    """Train (or load) the VAE, evaluate it and draw its figures (one behaviour trial)."""
    from dppt.behavior.cli import train_and_report

    return _bundle(train_and_report, behavior=unit.behavior, profile=unit.profile)


class BehaviorStage(Stage):
    name, title, notebook = "behavior", "Behaviour super-layer (trajectory VAEs)", \
        "behavior_models"
    modules = ("dppt.behavior.cli",)
    options = ("behaviors",)
    metrics = ("recon_tool_error_cm_median", "recon_tool_error_cm_p90", "prior_valid_fraction",
               "coverage_cm_median", "coverage_cm_p90", "dataset_coverage_cm_median",
               "active_units", "n_trajectories", "epochs", "train_seconds")

    def plan(self, profile: str, behaviors: Any = None) -> list[Trial]:
        from dppt.behavior.blind import BEHAVIOURS

        profile = _check_profile(profile)
        return [Trial(self.name, behavior_trial, BehaviorUnit(b, profile))
                for b in _names("behaviors", behaviors, BEHAVIOURS)]

    def prepare(self, trials, options):
        from dppt.behavior.model import load_behavior

        checkpoints = {}
        for t in trials:
            _, info = load_behavior(t.config.behavior, t.config.profile,
                                    progress=LIBRARY_PROGRESS["enabled"])
            checkpoints[t.config.behavior] = Path(info["checkpoint"]).name
        return ([replace(t, deps={"vae": checkpoints[t.config.behavior]}) for t in trials],
                {"checkpoints": checkpoints})

    def assemble(self, sweep, profile, options, extra) -> StageOutput:
        records = [r["record"] for r in sweep.results]
        summary = pd.DataFrame([{"behavior": r["behavior"],
                                 **{m: r.get(m) for m in self.metrics}} for r in records])
        files = {name: data for r in sweep.results for name, data in r["files"].items()}
        provenance = base_provenance(self, profile, options, sweep) | extra
        return StageOutput(self.name, {"summary": summary}, provenance, files)


# ------------------------------------------------------------------------------- perception
@dataclass(frozen=True)
class PerceptionUnit:
    """One perception dataset variant: build, train f_p (cached), evaluate, draw Fig. 7."""

    variant: str
    profile: str
    seed: int = 0


def perception_trial(unit: PerceptionUnit) -> dict[str, Any]:
    """Train (or load) the spatial autoencoder of one variant and evaluate it."""
    from dppt.perception.cli import train_perception

    return _bundle(train_perception, variant=unit.variant, profile=unit.profile,
                   seed=unit.seed)


def perception_dependency(variant: str, profile: str, seed: int = 0) -> dict[str, str]:
    """Cache keys of a perception model's training set and training config (as ``dppt
    train-perception`` builds them), without rendering or training anything."""
    from dppt.perception.cli import configs

    data, train = configs(variant, profile, seed)
    return {"dataset": data.key(), "train": config_hash(train)}


class PerceptionStage(Stage):
    name, title, notebook = "perception", "Perception super-layer (spatial autoencoder)", \
        "perception"
    modules = ("dppt.perception.cli",)
    options = ("variants", "seed")

    def plan(self, profile: str, variants: Any = None, seed: Any = 0) -> list[Trial]:
        from dppt.perception.dataset import VARIANTS

        profile = _check_profile(profile)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        return [Trial(self.name, perception_trial, PerceptionUnit(v, profile, seed))
                for v in _names("variants", variants, VARIANTS)]

    def prepare(self, trials, options):
        deps = {t.config.variant: perception_dependency(t.config.variant, t.config.profile,
                                                        t.config.seed) for t in trials}
        return ([replace(t, deps=deps[t.config.variant]) for t in trials],
                {"dependencies": deps})

    def assemble(self, sweep, profile, options, extra) -> StageOutput:
        rows = []
        for result in sweep.results:
            r = result["record"]
            errors, p90 = r.get("position_error_cm", {}), r.get("position_error_cm_p90", {})
            rows.append({"variant": r["variant"],
                         **{f"error_cm_{c}": errors.get(c) for c in ("none", "known", "unknown")},
                         **{f"error_cm_p90_{c}": p90.get(c) for c in ("none", "known",
                                                                      "unknown")},
                         "recon_loss_none": r.get("recon_loss", {}).get("none"),
                         "n_train_images": r.get("n_train_images"),
                         "train_seconds": r.get("train_seconds")})
        files = {name: data for r in sweep.results for name, data in r["files"].items()}
        provenance = base_provenance(self, profile, options, sweep) | extra
        return StageOutput(self.name, {"summary": pd.DataFrame(rows).dropna(axis=1, how="all")},
                           provenance, files)


# --------------------------------------------------------------------------------- reaching
def _ordered(frame: pd.DataFrame, keys: Sequence[str], orders: dict[str, Sequence[str]]
             ) -> pd.DataFrame:
    """Stable sort by ``keys``, named columns in their canonical order (the experiments')."""
    def sort_key(col: pd.Series) -> pd.Series:
        if col.name in orders:
            return col.map({v: i for i, v in enumerate(orders[col.name])})
        return col

    keys = [k for k in keys if k in frame]
    return frame.sort_values(keys, key=sort_key, kind="stable").reset_index(drop=True)


@dataclass(frozen=True)
class ReachingReferences:
    """The reference rows of Table I (untrained policy, decoder ceiling): one more trial."""

    seed: int
    trials: int
    n_targets: int
    behavior: str
    n_samples: int


def reaching_references(config: ReachingReferences) -> Any:
    """:func:`dppt.experiments.reaching.references` of a reaching run (cached like a trial)."""
    from dppt.experiments.reaching import references

    return references(config.seed, config.trials, config.n_targets, config.behavior,
                      config.n_samples)


class ReachingStage(Stage):
    """Reaching as the experiment's trials plus its references; assembled as ``run_reaching``."""

    name, title, notebook = "reaching", "Simulated reaching: Fig. 5 and Table I", "reaching"
    modules = ("dppt.experiments.reaching",)
    options = ("trials", "algorithms", "variants", "reward_types", "seed", "n_iterations",
               "n_episodes", "n_targets")

    def plan(self, profile: str, **options: Any) -> list[Trial]:
        from dppt.experiments import reaching

        configs = reaching.plan(_check_profile(profile), **options)
        if any(c.variant == "sb3_contrib" for c in configs) and reaching.peers_missing():
            configs = [c for c in configs if c.variant != "sb3_contrib"]
            if not configs:
                raise ValueError(f"nothing to run: variants=['sb3_contrib'] but "
                                 f"{reaching.peers_missing()}")
        first = configs[0]
        refs = ReachingReferences(first.seed, max(c.trial for c in configs) + 1,
                                  first.n_targets, first.behavior,
                                  reaching.PROFILES[profile].ceiling_samples)
        return ([Trial(self.name, reaching.run_trial, c) for c in configs] +
                [Trial(self.name, reaching_references, refs)])

    def prepare(self, trials, options):
        from dppt.behavior.model import load_behavior
        from dppt.experiments import reaching

        profile = trials[0].config.behavior
        _, info = load_behavior("grasp", profile, progress=LIBRARY_PROGRESS["enabled"])
        skipped = {}
        requested = options.get("variants") or reaching.VARIANTS
        requested = requested.split(",") if isinstance(requested, str) else requested
        if "sb3_contrib" in requested and (reason := reaching.peers_missing()):
            warnings.warn(f"skipping the sb3_contrib peer rows: {reason}", RuntimeWarning,
                          stacklevel=2)
            skipped["sb3_contrib"] = reason
        checkpoint = Path(info["checkpoint"]).name
        return [replace(t, deps={"vae": checkpoint}) for t in trials], {
            "skipped": skipped,
            "behavior": {"behavior": "grasp", "profile": profile, "checkpoint": checkpoint}}

    def assemble(self, sweep, profile, options, extra) -> StageOutput:
        from dppt.experiments import reaching
        from dppt.sim.tasks.reach import REWARD_TYPES

        orders = {"algorithm": reaching.ALGORITHMS, "variant": reaching.VARIANTS,
                  "reward_type": REWARD_TYPES, "targets": reaching.TARGET_SETS,
                  "eval_reward": REWARD_TYPES}
        *results, refs = sweep.results
        configs = [t.config for t in sweep.trials[:-1]]
        keys = ["algorithm", "variant", "reward_type", "trial"]
        curves = _ordered(pd.concat([r.curves for r in results], ignore_index=True),
                          [*keys, "iteration"], orders)
        evaluation = _ordered(pd.concat([r.evaluation for r in results], ignore_index=True),
                              [*keys, "targets", "eval_reward"], orders)
        first, ref_config = configs[0], sweep.trials[-1].config
        table = reaching.table1(evaluation, first.seed)
        seconds: dict[str, float] = {}
        for config, s in zip(configs, sweep.seconds, strict=False):
            name = f"{config.algorithm}/{config.variant}"
            seconds[name] = round(seconds.get(name, 0.0) + s, 3)
        provenance = {
            "experiment": "reaching (paper Sec. IV-B, Fig. 5, Table I)",
            **base_provenance(self, profile, options, sweep),
            "sizes": {"trials": ref_config.trials, "n_iterations": first.n_iterations,
                      "n_episodes": first.n_episodes, "n_targets": first.n_targets},
            "algorithms": sorted({c.algorithm for c in configs}, key=reaching.ALGORITHMS.index),
            "variants": sorted({c.variant for c in configs}, key=reaching.VARIANTS.index),
            "reward_types": sorted({c.reward_type for c in configs}, key=REWARD_TYPES.index),
            "seed": first.seed,
            "trial_seeds": {t: reaching.trial_seed(first.seed, t)
                            for t in range(ref_config.trials)},
            **extra,
            "duration_seconds": round(sweep.wall_seconds, 3),
            "trial_seconds": seconds,
            "versions": library_versions(),
            "paper_table1": reaching.PAPER_TABLE1,
            "ceiling_samples": ref_config.n_samples,
        }
        payload = {"curves": curves, "evaluation": evaluation, "table1": table,
                   "references": refs, "provenance": provenance,
                   "targets": reaching.targets_frame(first.seed, ref_config.trials,
                                                     first.n_targets)}
        return StageOutput(self.name, {"table1": table, "curves": curves,
                                       "evaluation": evaluation, "references": refs},
                           provenance, payload=payload)

    def write(self, output: StageOutput, out: Path) -> list[Path]:
        from dppt.experiments.reaching import write_outputs

        return write_outputs(out, output.payload)  # provenance.json is written last

    def expected_files(self, output: StageOutput) -> list[str]:
        return ["curves.csv", "evaluation.csv", "table1.csv", "table1.md", "provenance.json"]




# ------------------------------------------------------------------------------ robot tasks
class RobotTasksStage(Stage):
    name, title, notebook = "robot_tasks", "Grasping and throwing: Fig. 6 and Table II", \
        "robot_tasks"
    modules = ("dppt.experiments.robot_tasks", "dppt.perception.cli")
    options = ("seeds", "tasks", "perception_variants", "trained_in")

    def plan(self, profile: str, **options: Any) -> list[Trial]:
        from dppt.experiments import robot_diagnostics, robot_tasks

        for name in ("tasks", "perception_variants", "trained_in"):
            if isinstance(options.get(name), str):
                options[name] = [options[name]]
        runs = robot_tasks.plan(_check_profile(profile), **options)
        tasks = tuple(t for t in robot_tasks.TASKS if any(c.task == t for c in runs))
        diagnosis = robot_diagnostics.plan(profile, max(c.seed for c in runs) + 1, tasks)
        return ([Trial(self.name, robot_tasks.run, c) for c in runs] +
                [Trial(self.name, robot_diagnostics.diagnose, c) for c in diagnosis])

    def prepare(self, trials, options):
        from dppt.behavior.model import load_behavior
        from dppt.experiments import robot_tasks
        from dppt.sim.tasks import TASKS

        checkpoints, perception = {}, {}
        for t in trials:
            c = t.config
            behavior = TASKS[c.task].behaviour
            if behavior not in checkpoints:
                _, info = load_behavior(behavior, c.behavior_profile,
                                        progress=LIBRARY_PROGRESS["enabled"])
                checkpoints[behavior] = Path(info["checkpoint"]).name
            if isinstance(c, robot_tasks.RunConfig) and c.perception_variant not in perception:
                robot_tasks.load_perception(c.perception_variant, c.perception_profile)
                perception[c.perception_variant] = perception_dependency(
                    c.perception_variant, c.perception_profile)
        trials = [replace(t, deps={"vae": checkpoints[TASKS[t.config.task].behaviour]} | (
            {"perception": perception[t.config.perception_variant]}
            if isinstance(t.config, robot_tasks.RunConfig) else {})) for t in trials]
        return trials, {"behavior_checkpoints": checkpoints, "perception": perception}

    def assemble(self, sweep, profile, options, extra) -> StageOutput:
        from dppt.experiments import robot_tasks

        runs = [r for r in sweep.results if isinstance(r, robot_tasks.RunResult)]
        seconds = [s for r, s in zip(sweep.results, sweep.seconds, strict=True)
                   if isinstance(r, robot_tasks.RunResult)]
        diagnoses = [r for r in sweep.results if isinstance(r, pd.DataFrame)]
        curves = pd.concat([r.curves for r in runs], ignore_index=True)
        evaluation = pd.concat([r.evaluation for r in runs], ignore_index=True)
        table = robot_tasks.table2(evaluation)
        configs = [r.config for r in runs]
        provenance = {
            "experiment": "robot tasks (paper Sec. IV-C, Fig. 6, Table II)",
            **base_provenance(self, profile, options, sweep), **extra,
            "seeds": sorted({c.seed for c in configs}), "runs": [asdict(c) for c in configs],
            "run_seconds": [round(s, 3) for s in seconds],
            "duration_seconds": round(sweep.wall_seconds, 3),
            "paper_table2": robot_tasks.PAPER_TABLE2,
        }
        tables = {"table2": table, "curves": curves, "evaluation": evaluation}
        if diagnoses:  # which layer limits Table II (dppt.experiments.robot_diagnostics)
            tables["diagnosis"] = pd.concat(diagnoses, ignore_index=True)
        return StageOutput(self.name, tables, provenance, payload=curves)

    def write(self, output: StageOutput, out: Path) -> list[Path]:
        from dppt.experiments.robot_tasks import fig6

        paths = [write_csv(out / f"{n}.csv", table) for n, table in output.tables.items()]
        paths.append(fig6(output.payload, out / "fig6.png"))
        paths.append(write_json(out / "provenance.json", output.provenance))
        return paths

    def expected_files(self, output: StageOutput) -> list[str]:
        return [*(f"{n}.csv" for n in output.tables), "fig6.png", "provenance.json"]


#: every stage, in dependency order
STAGES: dict[str, Stage] = {s.name: s for s in (BehaviorStage(), PerceptionStage(),
                                                ReachingStage(), RobotTasksStage())}


def get_stage(name: Any) -> Stage:
    if name not in STAGES:
        raise ValueError(f"stage must be one of {tuple(STAGES)}, got {name!r}")
    return STAGES[name]

