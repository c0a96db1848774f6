"""What every stage shares (docs/design.md §9, *Reproduction*): :class:`Stage` and the hooks a
stage fills in (its trials, the models they load, the assembly of its tables, the files drawn
from them), :class:`StageOutput`, and the writers of ``config.json`` (:func:`write_config`) and,
last, ``provenance.json`` (:func:`write_provenance`: commit, protocol, machine, cache counts,
timings, the :func:`sweep_key`, and the :func:`manifest` of every file's SHA-256 and every
table's shape). A trial's code fingerprint (:func:`trial_code`) covers the one algorithm module
it trains with.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from dppt.fingerprint import code_fingerprint, imports
from dppt.hardware import compute_class, instruction_sets, resolve
from dppt.io import (
    atomic_write,
    config_hash,
    file_digest,
    git_commit,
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


def sweep_files(sweep: SweepResult) -> dict[str, bytes]:
    return {name: data for r in sweep.results for name, data in r["files"].items()}


def pre_work(todo: list[Trial], desc: str, unit: str, jobs: int, backend: str,
             ray_address: str | None = None, progress: bool = False) -> Iterator[Any]:
    """The results of a stage's uncached jobs before its trials (its models, its observation
    store), as they finish on ``jobs`` workers, with a progress bar."""
    with tqdm(total=len(todo), desc=desc, unit=unit, disable=not progress or not todo,
              leave=False) as bar:
        for _, result, _ in execute_trials(todo, jobs, backend, ray_address):
            yield result
            bar.update()


def text_writer(text: str) -> Callable[[Path], Path]:
    """A :meth:`Stage.drawn` writer of a generated text (a reading, a Markdown table)."""
    return lambda path: atomic_write(path, lambda p: p.write_text(text))
