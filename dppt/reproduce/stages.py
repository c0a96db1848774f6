"""The seven stages of the reproduction: a protocol's trials, the models they load, the tables
(docs/design.md §9, *Reproduction*).

``STAGES`` (:func:`get_stage`) holds one :class:`Stage` per protocol of :mod:`dppt.protocols`:
``behavior`` (a trial per VAE), ``perception`` (per training-set variant), ``reaching`` (per
algorithm, variant, reward type and trial, plus Table I's reference rows), ``robot_tasks`` (per
Table II run, data-efficiency run and diagnosis measurement), ``regimes`` (per robot and
reaching cell), ``draws`` (per training draw's layer trials and headline runs) and
``behavior_study`` (per behaviour model's measures, reaching trial and reaching factor). A stage
plans :class:`~dppt.reproduce.sweep.Trial` objects (:meth:`Stage.plan`), trains or loads the
models they load before they run (:meth:`Stage.prepare`, which also fills ``Trial.deps`` and
``Trial.models``; the VAEs on the workers, :func:`train_vaes`), and assembles the finished
trials, in plan order, into a :class:`StageOutput` of tables and figures
(:meth:`Stage.assemble`), which :meth:`Stage.write` writes with ``config.json``
(:func:`write_config`) and, last, ``provenance.json``
(:func:`write_provenance`: commit, protocol, machine, cache counts, timings, the sweep key
:func:`sweep_key`, and the :func:`manifest` of every file's SHA-256 and every table's shape).
A trial's code fingerprint (:func:`trial_code`) covers the one algorithm module it trains with.
"""

from __future__ import annotations

import importlib.util
import json
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from dppt.fingerprint import code_fingerprint, imports
from dppt.hardware import compute_class, instruction_sets, resolve
from dppt.io import (
    atomic_write,
    cache_dir,
    config_hash,
    file_digest,
    git_commit,
    library_versions,
    machine,
    stored_digest,
    write_csv,
    write_json,
)
from dppt.protocols import (
    REACHING_ALGORITHMS,
    changed_knobs,
    is_reference,
    protocol_dict,
    protocol_hash,
)
from dppt.reproduce.sweep import SweepResult, Trial, execute_trials

#: the algorithm modules, one per algorithm name (``dppt/algos/<name>.py``): a trial's code
#: fingerprint includes only the one it trains with
ALGORITHM_MODULES = tuple(f"dppt.algos.{name}" for name in REACHING_ALGORITHMS)
PEERS_MODULE = "dppt.experiments.peers"


def trial_code(module: str, algorithm: str | None = None, peers: bool = False) -> str:
    """Fingerprint of a trial's code: ``module``'s closure, with one algorithm (or none) and the
    algorithm modules that one builds on (``trpo_replay`` imports ``trpo``)."""
    algos = [f"dppt.algos.{algorithm}"] if algorithm else []
    algos += [m for a in algos for m in imports(a) if m in ALGORITHM_MODULES]
    roots = [module, *algos] + ([PEERS_MODULE] if peers else [])
    return code_fingerprint(roots, exclude=(*ALGORITHM_MODULES, PEERS_MODULE))


@dataclass
class StageOutput:
    """What a stage's assembly produced: tables (DataFrames), files to write, provenance."""

    stage: str
    tables: dict[str, pd.DataFrame]
    provenance: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)
    sweep: SweepResult | None = None  #: the trials behind it (set by ``run_stage``)
    out: Path | None = None  #: where it was written (set by ``run_stage``)
    protocol: Any = None  #: the protocol it ran


class Stage:
    """A stage: a protocol's trials, shared-model warm-up, assembly and writing."""

    name: str = ""
    title: str = ""
    notebook: str = ""
    modules: tuple[str, ...] = ()  #: modules the stage needs (a missing one: stage unavailable)
    #: trials train multi-threaded networks: run one at a time on all cores whatever ``--jobs``
    #: (float sums, hence the models, depend on the thread count; the other stages' trials are
    #: single-threaded and give the same results serial or parallel)
    serial: bool = False

    def missing(self) -> str | None:
        """Why the stage cannot run in this checkout (a module not installed), or None."""
        for module in self.modules:
            try:
                found = importlib.util.find_spec(module) is not None
            except ModuleNotFoundError:
                found = False
            if not found:
                return f"{module} is not available"
        return None

    def plan(self, protocol: Any) -> list[Trial]:
        raise NotImplementedError

    def dependencies(self, trials: list[Trial]) -> tuple[list[Trial], dict[str, Any]]:
        """The trials with their ``deps`` (the cache keys of the models they load, computed
        without training anything) and provenance extras."""
        return trials, {}

    def train_models(self, trials: list[Trial], jobs: int = 1, backend: str = "loky",
                     ray_address: str | None = None, progress: bool = False) -> dict[str, Any]:
        """Train (or load) the models the trials load, before they run, so that their digests
        can be recorded with the trials (:meth:`prepare`); returns provenance extras."""
        return {}

    def model_files(self, trials: list[Trial]) -> list[dict[str, Path]]:
        """Per trial (with its ``deps``), the model files it loads (``{name: path}``): the
        ones :meth:`train_models` trained or loaded, whose digests the trial records."""
        return [{} for _ in trials]

    def prepare(self, trials: list[Trial], progress: bool = False, jobs: int = 1,
                backend: str = "loky", ray_address: str | None = None
                ) -> tuple[list[Trial], dict[str, Any]]:
        """:meth:`train_models` (on ``jobs`` workers where a stage can), then
        :meth:`dependencies`, then each trial's ``models``: the digests of its
        :meth:`model_files`, as recorded beside them (and just verified, when the models were
        loaded): trials ready to be dispatched, and provenance extras."""
        trained = self.train_models(trials, jobs, backend, ray_address, progress)
        trials, extra = self.dependencies(trials)
        extra = trained | extra
        digests: dict[Path, str | None] = {}
        ready = []
        for trial, files in zip(trials, self.model_files(trials), strict=True):
            for path in files.values():
                if path not in digests:
                    digests[path] = stored_digest(path)
            ready.append(replace(trial, models={n: digests[p] for n, p in files.items()}
                                 or None))
        return ready, extra

    def precompute(self, trials: list[Trial], jobs: int, backend: str,
                   ray_address: str | None = None, progress: bool = False) -> dict[str, Any]:
        """Work the unfinished trials share, done once before they run (on ``jobs``); returns
        provenance extras. Nothing by default."""
        return {}

    def assemble(self, sweep: SweepResult, protocol: Any, extra: dict[str, Any]) -> StageOutput:
        raise NotImplementedError

    def write(self, output: StageOutput, out: Path) -> list[Path]:
        """Write the stage's outputs under ``out`` (each file atomically), then
        ``provenance.json`` with their :func:`manifest`; returns the paths."""
        paths = self.write_files(output, out)
        paths.append(write_provenance(out, output, paths))
        return paths

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        """The files drawn from the stage's tables (figures, readings): ``{file name: writer}``,
        each writer given the file's path. None by default."""
        return {}

    def write_files(self, output: StageOutput, out: Path) -> list[Path]:
        """Write every output but ``provenance.json`` (each atomically): ``files``, a CSV per
        table, the :meth:`drawn` files and ``config.json``; returns the paths."""
        paths = [atomic_write(out / name, lambda p, d=data: p.write_bytes(d))
                 for name, data in output.files.items()]
        paths += [write_csv(out / f"{name}.csv", table) for name, table in output.tables.items()]
        paths += [draw(out / name) for name, draw in self.drawn(output).items()]
        paths.append(write_config(out, output.protocol, self.name))
        return paths

    def expected_files(self, output: StageOutput) -> list[str]:
        return [*output.files, *(f"{n}.csv" for n in output.tables), *self.drawn(output),
                "config.json", "provenance.json"]


def write_config(out: Path, protocol: Any, stage: str) -> Path:
    """``config.json``: the protocol a stage ran, its hash and what differs from its profile
    (strict JSON: a non-finite value, which validation refuses, would be a ValueError)."""
    return write_json(out / "config.json", {"stage": stage, "hash": protocol_hash(protocol),
                                            "reference": is_reference(protocol),
                                            "changed": changed_knobs(protocol),
                                            "protocol": protocol_dict(protocol)},
                      allow_nan=False)


def manifest(out: Path, paths: Sequence[Path], tables: dict[str, pd.DataFrame]
             ) -> dict[str, dict[str, Any]]:
    """``{file name: {"sha256": hex, ["rows": n, "columns": [...]]}}`` of the files a stage
    wrote in ``out`` (``provenance.json`` aside); a CSV also records its expected shape: the
    rows and columns of its table in ``tables`` (else as written)."""
    entries: dict[str, dict[str, Any]] = {}
    for path in sorted({Path(p) for p in paths}, key=lambda p: p.name):
        if path.name == "provenance.json":
            continue
        entry: dict[str, Any] = {"sha256": file_digest(path)}
        if path.suffix == ".csv":
            table = tables[path.stem] if path.stem in tables else pd.read_csv(path)
            entry.update(rows=len(table), columns=[str(c) for c in table.columns])
        entries[path.name] = entry
    return entries


def write_provenance(out: Path, output: StageOutput, paths: Sequence[Path]) -> Path:
    """``provenance.json`` (written last) with ``outputs``: the :func:`manifest` of ``paths``."""
    output.provenance = {**output.provenance,
                         "outputs": manifest(Path(out), paths, output.tables)}
    return write_json(Path(out) / "provenance.json", output.provenance)


def base_provenance(stage: Stage, protocol: Any, sweep: SweepResult) -> dict[str, Any]:
    """Provenance every stage records: commit, protocol, machine, the resolved device and
    precision of network training with its compute class and each library's instruction set
    (:mod:`dppt.hardware`), and the sweep's bookkeeping."""
    return {
        "stage": stage.name,
        "git_commit": git_commit(),
        "profile": protocol.profile,
        "protocol": protocol_dict(protocol),
        "protocol_hash": protocol_hash(protocol),
        "reference": is_reference(protocol),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine(),
        "hardware": {**asdict(resolve()), "compute": compute_class(),
                     "instruction_sets": instruction_sets()},
        "sweep": {"key": sweep_key(sweep.trials), "trials": len(sweep.trials),
                  "cached": sweep.cached, "ran": sweep.ran,
                  "compute_seconds": round(sum(sweep.seconds), 3),
                  "wall_seconds": round(sweep.wall_seconds, 3)},
    }


def sweep_key(trials: Sequence[Trial]) -> str:
    """A hash of the trial keys of a stage run: equal keys, equal tables."""
    return config_hash([t.key for t in trials])


def _files(sweep: SweepResult) -> dict[str, bytes]:
    return {name: data for r in sweep.results for name, data in r["files"].items()}


# -------------------------------------------------------------------------------- behaviour
def vae_key(spec: Any) -> str:
    """The cache key (checkpoint name) of a behaviour model, without training it."""
    from dppt.behavior.model import checkpoint_stem

    return checkpoint_stem(spec).name


def vae_file(key: str) -> Path:
    """The weights file of the behaviour model of cache key ``key`` (:func:`vae_key`)."""
    return cache_dir() / "behavior" / f"{key}.pt"


def train_vaes(stage: str, specs: Iterable[Any], jobs: int = 1, backend: str = "loky",
               ray_address: str | None = None, progress: bool = False) -> dict[str, Any]:
    """Train the VAEs among the behaviour-model ``specs`` that the cache lacks, ``jobs`` at a
    time, each in a worker: a VAE always trains on one torch thread
    (:func:`dppt.behavior.vae.train_vae`), so these are the networks a serial run trains.
    Returns ``{"trained": n, "seconds": s}``."""
    todo = [Trial(stage, _train_behavior, s) for s in dict.fromkeys(specs)
            if s.kind == "vae" and not vae_file(vae_key(s)).exists()]
    start = time.perf_counter()
    for _ in _pre_work(todo, f"{stage} models", "model", jobs, backend, ray_address, progress):
        pass
    return {"trained": len(todo), "seconds": round(time.perf_counter() - start, 3)}


def _train_behavior(spec: Any) -> None:
    """Train (or load) one behaviour model in this process: a job of :func:`train_vaes`."""
    from dppt.behavior.model import load_behavior

    load_behavior(spec, progress=False)


def _pre_work(todo: list[Trial], desc: str, unit: str, jobs: int, backend: str,
             ray_address: str | None = None, progress: bool = False) -> Iterator[Any]:
    """The results of a stage's uncached jobs before its trials (its models, its observation
    store), as they finish on ``jobs`` workers, with a progress bar."""
    with tqdm(total=len(todo), desc=desc, unit=unit, disable=not progress or not todo,
              leave=False) as bar:
        for _, result, _ in execute_trials(todo, jobs, backend, ray_address):
            yield result
            bar.update()


class BehaviorStage(Stage):
    name, title, notebook = "behavior", "Behaviour super-layer (trajectory VAEs)", \
        "behavior_models"
    modules = ("dppt.behavior.results",)
    metrics = ("recon_tool_error_cm_median", "recon_tool_error_cm_p90", "prior_valid_fraction",
               "coverage_cm_median", "coverage_cm_p90", "dataset_coverage_cm_median",
               "zero_latent_offset_cm", "prior_in_region_fraction",
               "zero_latent_offset_cm_robot", "prior_in_region_fraction_robot",
               "prior_hit_or_close_fraction", "prior_hit_fraction", "active_units",
               "n_trajectories", "epochs", "train_seconds")

    def plan(self, protocol) -> list[Trial]:
        from dppt.behavior.model import behavior_model
        from dppt.behavior.results import BehaviorTrial, behavior_trial

        code = trial_code("dppt.behavior.results")
        return [Trial(self.name, behavior_trial, BehaviorTrial(behavior_model(b, protocol)),
                      code=code) for b in protocol.behaviors]

    def dependencies(self, trials):
        checkpoints = {t.config.model.behavior: vae_key(t.config.model) for t in trials}
        return ([replace(t, deps={"vae": checkpoints[t.config.model.behavior]})
                 for t in trials], {"checkpoints": checkpoints})

    # no train_models: each trial trains (or loads) its own VAE, so with --jobs the behaviours
    # train in parallel (one torch thread each, the same networks as serially)

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        records = [r["record"] for r in sweep.results]
        summary = pd.DataFrame([{"behavior": r["behavior"],
                                 **{m: r.get(m) for m in self.metrics}} for r in records])
        provenance = base_provenance(self, protocol, sweep) | extra
        return StageOutput(self.name, {"summary": summary}, provenance, _files(sweep),
                           protocol=protocol)


# ------------------------------------------------------------------------------- perception
def perception_dependency(variant: str, protocol: Any) -> dict[str, str]:
    """Cache keys of a perception model (training set, training config and code), computed
    without rendering or training anything."""
    from dppt.perception.model import model_key, perception_model

    return model_key(*perception_model(variant, protocol))


class PerceptionStage(Stage):
    name, title, notebook = "perception", "Perception super-layer (spatial autoencoder)", \
        "perception"
    modules = ("dppt.perception.results",)
    conditions = ("none", "known", "unknown", "benchmark")
    serial = True

    def plan(self, protocol) -> list[Trial]:
        from dppt.perception.results import PerceptionTrial, perception_trial

        code = trial_code("dppt.perception.results")
        return [Trial(self.name, perception_trial, PerceptionTrial(v, protocol), code=code)
                for v in protocol.variants]

    def dependencies(self, trials):
        deps = {t.config.variant: perception_dependency(t.config.variant, t.config.protocol)
                for t in trials}
        return ([replace(t, deps=deps[t.config.variant]) for t in trials],
                {"dependencies": deps})

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        rows = []
        for result in sweep.results:
            r = result["record"]
            errors, p90 = r.get("position_error_cm", {}), r.get("position_error_p90_cm", {})
            rows.append({"variant": r["variant"],
                         **{f"error_cm_{c}": errors.get(c) for c in self.conditions},
                         **{f"error_cm_p90_{c}": p90.get(c) for c in self.conditions},
                         **{f"share_over_3cm_{c}": r.get("distractors", {}).get(c, {}).get(
                             "share_over_3cm") for c in self.conditions},
                         "recon_loss_none": r.get("recon_loss", {}).get("none"),
                         "n_train_images": r.get("n_train_images"),
                         "precision": r.get("train_config", {}).get("precision"),
                         "dataset_seconds": r.get("dataset_seconds"),
                         "train_seconds": r.get("train_seconds")})
        provenance = base_provenance(self, protocol, sweep) | extra
        # the held-out distractor benchmark, {variant: {condition: {median_cm, p90_cm,
        # share_over_3cm}}} (conditions include benchmark:<colour bin>)
        bench = {r["record"]["variant"]: r["record"]["distractors"] for r in sweep.results
                 if "distractors" in r["record"]}
        files = _files(sweep) | {"benchmark.json": (json.dumps(bench, indent=2) + "\n").encode()}
        return StageOutput(self.name, {"summary": pd.DataFrame(rows).dropna(axis=1, how="all")},
                           provenance, files, protocol=protocol)


# --------------------------------------------------------------------------------- reaching
class ReachingStage(Stage):
    """Reaching: the protocol's trials plus its reference rows, assembled into Table I."""

    name, title, notebook = "reaching", "Simulated reaching: Fig. 6 and Table I", "reaching"
    modules = ("dppt.experiments.reaching",)

    def plan(self, protocol) -> list[Trial]:
        from dppt.experiments import reaching

        configs = reaching.plan(protocol)
        if any(c.variant == "sb3_contrib" for c in configs) and (
                reason := reaching.peers_missing()):
            configs = [c for c in configs if c.variant != "sb3_contrib"]
            if not configs:
                raise ValueError(f"nothing to run: variants=['sb3_contrib'] but {reason}")
            warnings.warn(f"skipping the sb3_contrib peer rows: {reason}", RuntimeWarning,
                          stacklevel=2)
        first = configs[0]
        refs = reaching.ReferencesConfig(first.seed, protocol.trials, first.n_targets,
                                         first.behavior, protocol.ceiling_samples)
        module = "dppt.experiments.reaching"
        return ([Trial(self.name, reaching.run_trial, c,
                       code=(trial_code(module, peers=True) if c.variant == "sb3_contrib"
                             else trial_code(module, c.algorithm)))
                 for c in configs] +
                [Trial(self.name, reaching.run_references, refs, code=trial_code(module))])

    def dependencies(self, trials):
        key = vae_key(trials[0].config.behavior)
        return ([replace(t, deps={"vae": key}) for t in trials],
                {"behavior": {"behavior": "grasp", "checkpoint": key}})

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        from dppt.behavior.model import load_behavior

        load_behavior(trials[0].config.behavior, progress=progress)
        return {}

    def model_files(self, trials):
        return [{"vae": vae_file(t.deps["vae"])} for t in trials]

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        from dppt.experiments import reaching
        from dppt.sim.tasks.reach import REWARD_TYPES

        *results, refs = sweep.results
        configs = [t.config for t in sweep.trials[:-1]]
        keys = ["algorithm", "variant", "reward_type", "trial"]
        curves = reaching.ordered(pd.concat([r.curves for r in results], ignore_index=True),
                                  [*keys, "iteration"])
        evaluation = reaching.ordered(
            pd.concat([r.evaluation for r in results], ignore_index=True),
            [*keys, "targets", "eval_reward"])
        first, ref_config = configs[0], sweep.trials[-1].config
        table = reaching.table1(evaluation)
        missing = "sb3_contrib" in protocol.variants and reaching.peers_missing()
        seconds: dict[str, float] = {}
        for config, s in zip(configs, sweep.seconds, strict=False):
            name = f"{config.algorithm}/{config.variant}"
            seconds[name] = round(seconds.get(name, 0.0) + s, 3)
        provenance = {
            "experiment": "reaching (paper Sec. IV-B, Fig. 6, Table I)",
            **base_provenance(self, protocol, sweep),
            "sizes": {"trials": ref_config.trials, "n_iterations": first.n_iterations,
                      "n_episodes": first.n_episodes, "n_targets": first.n_targets},
            "algorithms": sorted({c.algorithm for c in configs}, key=reaching.ALGORITHMS.index),
            "variants": sorted({c.variant for c in configs}, key=reaching.VARIANTS.index),
            "reward_types": sorted({c.reward_type for c in configs}, key=REWARD_TYPES.index),
            "seed": first.seed,
            "skipped": {"sb3_contrib": missing} if missing else {},
            "trial_seeds": {t: reaching.trial_seed(first.seed, t)
                            for t in range(ref_config.trials)},
            **extra,
            "duration_seconds": round(sweep.wall_seconds, 3),
            "trial_seconds": seconds,
            "versions": library_versions(),
            "paper_table1": reaching.PAPER_TABLE1,
            "ceiling_samples": ref_config.n_samples,
        }
        targets = reaching.targets_frame(first.seed, ref_config.trials, first.n_targets)
        return StageOutput(self.name, {"curves": curves, "evaluation": evaluation,
                                       "table1": table, "references": refs,
                                       "targets": targets}, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        from dppt.experiments import figures
        from dppt.experiments.reaching import VARIANTS

        curves, text = output.tables["curves"], table1_text(output.tables)
        files = {"table1.md": text_writer(text)}
        variants = set(curves.variant)
        if "faithful" in variants:  # the paper's figure
            files[figures.REACHING_CURVES_PNG] = lambda p: figures.fig6_reaching_curves(
                curves, p, ("faithful",))
        if variants != {"faithful"}:
            files[figures.REACHING_CURVES_ALL_PNG] = lambda p: figures.fig6_reaching_curves(
                curves, p, VARIANTS)
        return files


def table1_text(tables: dict[str, pd.DataFrame]) -> str:
    """``table1.md``: Table I beside the paper's values (the README's view), with its caption."""
    from dppt.analysis.tables import markdown, table1_beside_paper

    n = sorted(tables["table1"].n_trials.unique().tolist())
    return ("Table I: the deterministic policy (mean action) after training, mean reward over "
            f"the targets, mean [t 95 % interval] over {n} trials; each policy scored with the "
            "reward it was trained with. References: the initial policy g_b(0) on every target, "
            "and the decoder's ceiling (the best prior sample per target).\n\n"
            + markdown(table1_beside_paper(tables["table1"], tables["references"])))


# ------------------------------------------------------------------------------ robot tasks
class RobotTasksStage(Stage):
    name, title, notebook = "robot_tasks", "Grasping and throwing: Fig. 7 and Table II", \
        "robot_tasks"
    modules = ("dppt.experiments.robot_tasks", "dppt.perception.model")

    def plan(self, protocol) -> list[Trial]:
        from dppt.experiments import robot_diagnostics, robot_tasks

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
        from dppt.behavior.model import load_behavior
        from dppt.experiments import robot_tasks
        from dppt.perception.model import load_perception

        start = time.perf_counter()
        specs = list(dict.fromkeys(_behavior_spec(t.config) for t in trials))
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
        from dppt.experiments import robot_tasks

        checkpoints, perception = {}, {}
        for t in trials:
            c, spec = t.config, _behavior_spec(t.config)
            if spec not in checkpoints:
                checkpoints[spec] = vae_key(spec)
            if isinstance(c, robot_tasks.RunConfig) and c.perception_variant not in perception:
                perception[c.perception_variant] = perception_dependency(
                    c.perception_variant, c.perception_profile)
        trials = [replace(t, deps={"vae": checkpoints[_behavior_spec(t.config)]} | (
            {"perception": perception[t.config.perception_variant]}
            if isinstance(t.config, robot_tasks.RunConfig) else {})) for t in trials]
        return trials, {"behavior_checkpoints": {s.behavior: k for s, k in checkpoints.items()},
                        "perception": perception}

    def precompute(self, trials, jobs, backend, ray_address=None, progress=False):
        """Render each scene the unfinished runs observe once and encode it once per ``f_p``
        (:func:`dppt.experiments.observations.fill`); the runs then read the states."""
        from dppt.experiments import observations, robot_tasks

        configs = [t.config for t in trials if isinstance(t.config, robot_tasks.RunConfig)
                   and not t.path.exists()]
        needs = observations.missing(observations.fill_needs(
            robot_tasks.observation_needs(configs)))
        jobs_ = observations.plan_fill(needs, max(1, -(-len(needs) // (4 * jobs))))
        start, renders = time.perf_counter(), 0
        fills = [Trial("observations", observations.run_fill, job) for job in jobs_]
        for result in _pre_work(fills, f"{self.name} observations", "job", jobs, backend,
                               ray_address, progress):
            observations.store_entries(result["entries"])
            renders += result["renders"]
        return {"observations": {"batches": len(needs), "renders": renders,
                                 "seconds": round(time.perf_counter() - start, 3),
                                 "store": observations.usage()}}

    def model_files(self, trials):
        from dppt.experiments import robot_tasks
        from dppt.perception.model import cached_stem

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
        from dppt.experiments import robot_tasks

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
        from dppt.experiments import figures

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


# ---------------------------------------------------------------------------------- regimes
class RegimesStage(RobotTasksStage):
    """The regime map (:mod:`dppt.experiments.regimes`): robot cells and reaching cells (the
    models they load are trained as for the robot tasks)."""

    name, title, notebook = "regimes", "In which regime does the paper's claim hold?", "regimes"
    modules = ("dppt.experiments.regimes", "dppt.perception.model")

    def plan(self, protocol) -> list[Trial]:
        from dppt.experiments import reaching, regimes, robot_tasks

        robot = regimes.robot_runs(protocol) if "robot" in protocol.parts else []
        reach = regimes.reaching_trials(protocol) if "reaching" in protocol.parts else []
        robot_code = trial_code("dppt.experiments.robot_tasks", "trpo")
        reach_code = trial_code("dppt.experiments.reaching", "trpo")
        return ([Trial(self.name, robot_tasks.run, c, code=robot_code) for c in robot] +
                [Trial(self.name, reaching.run_trial, c, code=reach_code) for c in reach])

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        from dppt.experiments import regimes, robot_tasks

        runs = [r for r in sweep.results if isinstance(r, robot_tasks.RunResult)]
        reach = [r for r in sweep.results if not isinstance(r, robot_tasks.RunResult)]
        tables: dict[str, pd.DataFrame] = {}
        if runs:
            tables["robot"] = regimes.robot_table(runs)
            tables["robot_curves"] = regimes.robot_curves(runs)
        if reach:
            tables["reaching"] = regimes.reaching_table(reach)
        provenance = {
            "experiment": "regime map (beyond the paper)",
            **base_provenance(self, protocol, sweep), **extra,
            "duration_seconds": observed_duration(sweep, extra),
            "paper": {"table2_none": regimes.PAPER_ROBOT, "table1_trpo_novel_continuous":
                      regimes.PAPER_REACHING},
        }
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        from dppt.experiments import figures, regimes

        robot, reach = output.tables.get("robot"), output.tables.get("reaching")
        files = {}
        if robot is not None and len(robot):
            files[figures.ROBOT_HEATMAP_PNG] = lambda p: figures.robot_heatmap(robot, p)
        if reach is not None and len(reach):
            files[figures.REACHING_HEATMAP_PNG] = lambda p: figures.reaching_heatmap(reach, p)
        return {**files, "reading.md": text_writer(regimes.reading(robot, reach))}


# ------------------------------------------------------------------------------ model draws
class DrawsStage(RobotTasksStage):
    """The model-draw study (:mod:`dppt.experiments.draws`): each training draw's layer trials
    (the behaviour and perception stages' own trials for draw 0) and Table II's headline runs
    on each draw (draw 0's are the robot-task stage's own runs, so their cache is shared)."""

    name, title, notebook = "draws", "How far do Table II's cells move with the layers' draws?", \
        "draws"
    modules = ("dppt.experiments.draws", "dppt.perception.model")

    def plan(self, protocol) -> list[Trial]:
        from dppt.behavior.model import behavior_model
        from dppt.behavior.results import BehaviorTrial, behavior_trial
        from dppt.experiments import draws, robot_tasks
        from dppt.perception.results import PerceptionTrial, perception_trial
        from dppt.sim.tasks import TASKS

        behaviours = list(dict.fromkeys(TASKS[t].behaviour for t in protocol.tasks))
        layers = []
        for draw in range(protocol.draws):
            behavior, perception = draws.layer_protocols(protocol, draw)
            layers += [Trial("behavior" if draw == 0 else self.name, behavior_trial,
                             BehaviorTrial(behavior_model(b, behavior)),
                             code=trial_code("dppt.behavior.results")) for b in behaviours]
            layers.append(Trial("perception" if draw == 0 else self.name, perception_trial,
                                PerceptionTrial("paper", perception),
                                code=trial_code("dppt.perception.results")))
        runs = [Trial("robot_tasks" if draws.draw_of(c) == 0 else self.name, robot_tasks.run,
                      c, code=trial_code("dppt.experiments.robot_tasks", c.policy_search))
                for c in draws.run_configs(protocol)]
        return layers + runs

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        return super().train_models([t for t in trials if _is_run(t)], jobs, backend,
                                    ray_address, progress)

    def dependencies(self, trials):
        vaes: dict[Any, str] = {}
        perception: dict[tuple[str, Any], dict[str, str]] = {}

        def vae(spec: Any) -> str:
            if spec not in vaes:
                vaes[spec] = vae_key(spec)
            return vaes[spec]

        def sae(variant: str, profile: Any) -> dict[str, str]:
            if (variant, profile) not in perception:
                perception[variant, profile] = perception_dependency(variant, profile)
            return perception[variant, profile]

        ready = []
        for t in trials:
            c = t.config
            if _is_run(t):
                deps = {"vae": vae(c.behavior_model),
                        "perception": sae(c.perception_variant, c.perception_profile)}
            elif hasattr(c, "model"):  # a behaviour trial
                deps = {"vae": vae(c.model)}
            else:  # a perception trial
                deps = sae(c.variant, c.protocol)
            ready.append(replace(t, deps=deps))
        return ready, {}

    def precompute(self, trials, jobs, backend, ray_address=None, progress=False):
        return super().precompute([t for t in trials if _is_run(t)], jobs, backend,
                                  ray_address, progress)

    def model_files(self, trials):
        runs = iter(super().model_files([t for t in trials if _is_run(t)]))
        return [next(runs) if _is_run(t) else {} for t in trials]

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        from dppt.experiments import draws, robot_tasks

        runs = [r for r in sweep.results if isinstance(r, robot_tasks.RunResult)]
        records = [{**result["record"], "draw": draws.draw_of(trial.config)}
                   for trial, result in zip(sweep.trials, sweep.results, strict=True)
                   if not _is_run(trial)]
        table = draws.runs_table(runs)
        tables = {"runs": table, "per_draw": draws.per_draw(table),
                  "spread": draws.spread(table), "layers": draws.layers_table(records)}
        provenance = {"experiment": "model draws (beyond the paper)",
                      **base_provenance(self, protocol, sweep), **extra,
                      "duration_seconds": observed_duration(sweep, extra)}
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        from dppt.experiments import draws, figures

        tables, files = output.tables, {}
        if len(tables["spread"]):
            files[figures.DRAWS_PNG] = lambda p: figures.draws_figure(tables["runs"],
                                                                      tables["spread"], p)
        return {**files, "reading.md": text_writer(draws.reading(tables["spread"],
                                                                    tables["layers"]))}


# ---------------------------------------------------------------------------- behaviour study
class BehaviorStudyStage(Stage):
    """The behaviour-model study (:mod:`dppt.experiments.behavior_study`): a measure trial per
    model, Table I's reaching trials in each model's latent space and the reaching factors.
    A trial that is one of Table I's (today's VAE at the reference factors) is the reaching
    stage's own, so their cache is shared. The models that are not trained yet train in
    parallel before the trials (:meth:`train_models`), one torch thread each."""

    name, title, notebook = "behavior_study", \
        "What makes the behaviour layer good for policy search?", "behavior_study"
    modules = ("dppt.experiments.behavior_study",)

    def plan(self, protocol) -> list[Trial]:
        from dppt.behavior.measures import measure
        from dppt.experiments import behavior_study as study
        from dppt.experiments import reaching
        from dppt.protocols import make_protocol

        table1 = set(reaching.plan(make_protocol("reaching", protocol.profile)))
        module = "dppt.experiments.reaching"

        def reach(c: Any) -> Trial:
            return Trial("reaching" if c in table1 else self.name, reaching.run_trial, c,
                         code=trial_code(module, c.algorithm))

        code = trial_code("dppt.behavior.measures")
        return ([Trial(self.name, measure, c, code=code)
                 for c in study.measure_configs(protocol)]
                + [reach(c) for _, c in study.reach_configs(protocol)]
                + [reach(c) for c in study.factor_configs(protocol)])

    def dependencies(self, trials):
        keys: dict[Any, str] = {}
        ready = []
        for t in trials:
            spec = _behavior_spec(t.config)
            if spec not in keys:
                keys[spec] = vae_key(spec)
            ready.append(replace(t, deps={"vae": keys[spec]}))
        return ready, {}

    def model_files(self, trials):
        """The VAE file each trial loads (none for the PCA baseline, fitted on load): the
        digests Table I's shared trials record, so the two stages' records agree."""
        return [{"vae": vae_file(t.deps["vae"])} if t.deps["vae"].startswith("vae-") else {}
                for t in trials]

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        """Train the VAEs that unfinished trials load and the cache lacks, ``jobs`` at a time
        (:func:`train_vaes`), before their digests are recorded with the trials."""
        specs = (_behavior_spec(t.config) for t in trials if not t.path.exists())
        return {"models": train_vaes(self.name, specs, jobs, backend, ray_address, progress)}

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        from dppt.experiments import behavior_study as study

        n_models = len(study.measure_configs(protocol))
        names = [name for name, _ in study.reach_configs(protocol)]
        records = sweep.results[:n_models]
        reach = sweep.results[n_models:n_models + len(names)]
        factors = study.factors_table(sweep.results[n_models + len(names):])
        evaluation = study.evaluation_frame(list(zip(names, reach, strict=True)))
        scores = study.scores_table(evaluation)
        models = study.models_table(study.family(protocol), records, scores)
        tables = {"models": models, "scores": scores, "evaluation": evaluation,
                  "reaching_factors": factors, "factors_summary": study.factors_summary(factors),
                  "correlations": study.correlations(models, protocol.policy_searches)}
        provenance = {"experiment": "behaviour-model study (beyond the paper)",
                      **base_provenance(self, protocol, sweep), **extra,
                      "duration_seconds": round(sweep.wall_seconds + extra.get(
                          "models", {}).get("seconds", 0.0), 3),
                      "paper": {"table1_trpo_novel_continuous": study.PAPER_TRPO_NOVEL}}
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        from dppt.analysis.tables import markdown
        from dppt.experiments import behavior_study as study
        from dppt.experiments import figures

        t = output.tables
        files = {}
        if len(t["models"]) and study.score_column("trpo", "continuous") in t["models"]:
            files[figures.BEHAVIOR_STUDY_PNG] = lambda p: figures.behavior_study_figure(
                t["models"], t["correlations"], p)
        return {**files, "table.md": text_writer(markdown(study.family_table(t["models"]))),
                "reading.md": text_writer(study.reading(t["models"], t["correlations"],
                                                        t["factors_summary"]))}


def text_writer(text: str) -> Callable[[Path], Path]:
    """A :meth:`Stage.drawn` writer of a generated text (a reading, a Markdown table)."""
    return lambda path: atomic_write(path, lambda p: p.write_text(text))


def _is_run(trial: Trial) -> bool:
    """Whether a trial is a robot run (not a layer trial of the draws stage)."""
    from dppt.experiments.robot_tasks import RunConfig

    return isinstance(trial.config, RunConfig)


def _behavior_spec(config: Any) -> Any:
    """The behaviour model a robot run, reaching trial or measure trial loads."""
    return (getattr(config, "behavior_model", None) or getattr(config, "model", None)
            or config.behavior)


#: every stage, in dependency order
STAGES: dict[str, Stage] = {s.name: s for s in (BehaviorStage(), PerceptionStage(),
                                                ReachingStage(), RobotTasksStage(),
                                                RegimesStage(), DrawsStage(),
                                                BehaviorStudyStage())}


def get_stage(name: Any) -> Stage:
    if name not in STAGES:
        raise ValueError(f"stage must be one of {tuple(STAGES)}, got {name!r}")
    return STAGES[name]
