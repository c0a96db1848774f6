"""Resumable sweeps of independent trials, in-process, with joblib (loky) or on a Ray cluster
(docs/design.md §9, *Reproduction*, *Cache, checkpoints*).

A :class:`Trial` is a top-level function applied to a frozen, picklable config dataclass; its
result is a pure function of the config. :func:`run_trials` loads every finished trial from
``<cache>/trials/<stage>/<key>.pkl`` (:func:`trials_dir`) and runs only the others, writing each
result at once, atomically and with its SHA-256 (:func:`save_trial`), so a re-run skips
finished work and a killed run resumes with exactly the results of an uninterrupted one. The
key (:func:`trial_key`) hashes the stage, the config's type and fields, the cache keys of the
models the trial loads (``Trial.deps``) and its code fingerprint (``Trial.code``). A trial
file that is unreadable or altered, or whose recorded model digests (``Trial.models``) differ
from the models' now, is reported and re-run (:func:`load_trial`).

Backends (:func:`validate_execution`): in-process when ``jobs == 1``; ``loky`` for
``jobs > 1``; ``ray`` (a running cluster's address, or a local instance with ``jobs`` CPUs).
Workers get :func:`worker_env`; the driver writes every result file.
"""

from __future__ import annotations

import os
import pickle
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from dppt.hardware import compute_key
from dppt.io import (
    CorruptArtefact,
    cache_dir,
    config_hash,
    digest_path,
    read_verified,
    remove_stale_temporaries,
    write_artefact,
)

BACKENDS = ("loky", "ray")
#: bump when the layout of a trial file changes (it is part of every key)
TRIAL_FORMAT = 2
#: environment variables forwarded to workers (rendering backend, caches, verification)
FORWARDED_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DPPT_CACHE", "DPPT_DEVICE", "DPPT_PRECISION",
                 "DPPT_VERIFY", "DPPT_OBSERVATION_STORE")
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "DPPT_THREADS",
              "LP_NUM_THREADS")


@dataclass(frozen=True)
class Trial:
    """One independent unit of work of a stage: ``fn(config)``, cached under :attr:`key`.

    ``deps`` names what the result depends on besides its config: the cache keys of the frozen
    models it loads (a behaviour VAE, a perception model). Those keys change when the models'
    data or configs do, so a trial computed with an older model is not mistaken for a finished
    one. ``models`` holds the content digests of the model files it loads (``{name: sha256}``,
    set once they are trained, :meth:`dppt.reproduce.stages.Stage.prepare`); it is not part of
    the key but is stored with the result, and a stored trial whose ``models`` differ is re-run.
    """

    stage: str
    fn: Callable[[Any], Any]
    config: Any
    deps: Any = None
    code: str = ""  #: fingerprint of the source the trial runs (``dppt.fingerprint``)
    models: Any = None  #: digests of the model files it loads (not in the key)

    @cached_property
    def key(self) -> str:
        return trial_key(self.stage, self.config, self.deps, self.code)

    @property
    def path(self) -> Path:
        return trials_dir(self.stage) / f"{self.key}.pkl"


def trial_key(stage: str, config: Any, deps: Any = None, code: str = "") -> str:
    """A stable hash of a trial: stage, config type and fields, dependencies, code, format, and
    the compute class outside the reference's (:func:`dppt.hardware.compute_key`: a trial's
    own numerics, numpy's and the policy's, differ between classes as a model's do)."""
    kind = f"{type(config).__module__}.{type(config).__qualname__}"
    return config_hash("dppt-trial", TRIAL_FORMAT, stage, kind, config, deps, code,
                       *compute_key())


def trials_dir(stage: str) -> Path:
    """Where the finished trials of ``stage`` are kept (in the cache, never in git)."""
    return cache_dir() / "trials" / stage


def validate_execution(jobs: Any, backend: Any) -> tuple[int, str]:
    """Check ``jobs`` and ``backend`` (ValueError naming the parameter and the allowed values)."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as err:
            raise ValueError("backend 'ray' needs the optional extra: pip install -e '.[ray]' "
                             f"({err})") from err
    return jobs, backend


def worker_env(threads: int) -> dict[str, str]:
    """Environment of a worker: rendering backend, cache location and ``threads`` per library."""
    env = {name: os.environ[name] for name in FORWARDED_ENV if name in os.environ}
    env.setdefault("DPPT_CACHE", str(cache_dir()))
    env.update({name: str(threads) for name in THREAD_ENV})
    return env


def execute(fn: Callable[[Any], Any], config: Any, env: dict[str, str] | None = None
            ) -> tuple[Any, float]:
    """Run one trial in a worker (after applying ``env``); return its result and its seconds."""
    if env:
        os.environ.update(env)
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(int(env["OMP_NUM_THREADS"]))
        _keep_worker()
    start = time.perf_counter()
    result = fn(config)
    return result, time.perf_counter() - start


#: a worker's memory may grow this much before loky replaces it (its default, 300 MB, is less
#: than the process's caches of models and tasks, which are bounded, not leaks)
WORKER_MEMORY_GROWTH = 4_000_000_000


def _keep_worker() -> None:
    """Let a loky worker keep its caches (renderers, rollout pools, frozen models) between
    trials instead of being restarted as a presumed memory leak."""
    executor = sys.modules.get("joblib.externals.loky.process_executor")
    if executor is not None and getattr(executor, "_MAX_MEMORY_LEAK_SIZE", 0) < \
            WORKER_MEMORY_GROWTH:
        executor._MAX_MEMORY_LEAK_SIZE = WORKER_MEMORY_GROWTH


def load_trial(trial: Trial) -> dict[str, Any] | None:
    """The stored record of a finished trial, or None (not run yet, or to be re-run).

    A file that is unreadable or does not match its digest is reported (a RuntimeWarning
    naming it), deleted and re-run; so is a trial whose ``models`` digests differ from the
    ones it was computed with. A file of another config is an error.
    """
    try:
        record = pickle.loads(read_verified(trial.path))
    except FileNotFoundError:
        return None
    except (CorruptArtefact, EOFError, pickle.UnpicklingError, AttributeError, ImportError,
            IndexError, ValueError) as err:
        warnings.warn(f"ignoring unreadable trial file {trial.path} ({err}); re-running it",
                      RuntimeWarning, stacklevel=2)
        trial.path.unlink(missing_ok=True)
        digest_path(trial.path).unlink(missing_ok=True)
        return None
    if (record.get("config"), record.get("stage"), record.get("deps")) != (
            trial.config, trial.stage, trial.deps):
        raise ValueError(f"trial file {trial.path} holds {record.get('config')!r}, expected "
                         f"{trial.config!r}; delete it")
    if record.get("models") != trial.models:
        warnings.warn(f"trial file {trial.path} was computed with models {record.get('models')}"
                      f", now {trial.models} (a model was rebuilt); re-running it",
                      RuntimeWarning, stacklevel=2)
        return None
    return record


def save_trial(trial: Trial, result: Any, seconds: float) -> dict[str, Any]:
    """Atomically store a finished trial with its digest (the file appears complete or not at
    all; :func:`dppt.io.write_artefact`)."""
    record = {"stage": trial.stage, "key": trial.key, "config": trial.config,
              "deps": trial.deps, "models": trial.models, "result": result, "seconds": seconds,
              "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_artefact(trial.path, pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL))
    return record


@dataclass
class SweepResult:
    """The trials' results in plan order, with how many came from the cache and their costs."""

    trials: list[Trial]
    results: list[Any]
    seconds: list[float]  #: compute seconds of each trial (when it was run)
    cached: int  #: trials found finished before this call (a repeated one each time)
    wall_seconds: float

    @property
    def ran(self) -> int:
        return len(self.trials) - self.cached


def run_trials(trials: Sequence[Trial], jobs: int = 1, backend: str = "loky",
               progress: bool = True, desc: str = "trials", ray_address: str | None = None
               ) -> SweepResult:
    """Run every unfinished trial (finished ones are loaded) and return all results in order."""
    jobs, backend = validate_execution(jobs, backend)
    start = time.perf_counter()
    records: dict[str, dict[str, Any]] = {}
    for folder in {trials_dir(t.stage) for t in trials}:
        remove_stale_temporaries(folder)  # of writes that were killed
    todo: dict[str, Trial] = {}  # unfinished trials by key (a repeated config runs once)
    for trial in trials:
        if trial.key in records or trial.key in todo:
            continue
        record = load_trial(trial)
        if record is None:
            todo[trial.key] = trial
        else:
            records[trial.key] = record
    cached = sum(t.key in records for t in trials)  # a repeated config counts each time
    bar = tqdm(total=len(records) + len(todo), initial=len(records), desc=desc, unit="trial",
               disable=not progress, leave=False)
    for trial, result, seconds in execute_trials(list(todo.values()), jobs, backend,
                                                 ray_address):
        records[trial.key] = save_trial(trial, result, seconds)
        bar.update()
    bar.close()
    ordered = [records[t.key] for t in trials]
    return SweepResult(list(trials), [r["result"] for r in ordered],
                       [r["seconds"] for r in ordered], cached, time.perf_counter() - start)


def execute_trials(todo: list[Trial], jobs: int, backend: str, ray_address: str | None = None
                   ) -> Iterator[tuple[Trial, Any, float]]:
    """Run ``todo`` (nothing cached) and yield ``(trial, result, seconds)`` as trials finish,
    on the chosen backend (:func:`run_trials` caches them; a stage's pre-work need not).

    A lone trial runs in this process, as with ``jobs=1`` (joblib would run it here too), and
    without the workers' thread settings: those would outlast it here and change the networks
    this process trains next on all cores (the ``f_p`` models, whose float sums depend on the
    thread count; docs/design.md §10).
    """
    if not todo:
        return
    if backend == "ray":
        yield from _execute_ray(todo, jobs, ray_address)
    elif jobs == 1 or len(todo) == 1:
        for trial in todo:
            yield trial, *execute(trial.fn, trial.config)
    else:
        from joblib import Parallel, delayed, parallel_config

        threads = max(1, (os.cpu_count() or 1) // jobs)
        env = worker_env(threads)
        with parallel_config(backend="loky", inner_max_num_threads=threads):
            outputs = Parallel(n_jobs=min(jobs, len(todo)), return_as="generator_unordered")(
                delayed(_indexed)(i, t.fn, t.config, env) for i, t in enumerate(todo))
            for i, result, seconds in outputs:
                yield todo[i], result, seconds


def _indexed(index: int, fn: Callable[[Any], Any], config: Any, env: dict[str, str]
             ) -> tuple[int, Any, float]:
    return index, *execute(fn, config, env)


def init_ray(jobs: int, address: str | None = None) -> None:
    """Connect to the Ray cluster at ``address`` (or ``$RAY_ADDRESS``), else start a local one.

    Workers get :func:`worker_env` with one thread per library (a Ray task holds one CPU).
    """
    import ray

    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    runtime_env = {"env_vars": worker_env(1)}
    if address:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
    else:
        ray.init(num_cpus=jobs, include_dashboard=False, runtime_env=runtime_env,
                 log_to_driver=False)


def _execute_ray(todo: list[Trial], jobs: int, address: str | None
                 ) -> Iterator[tuple[Trial, Any, float]]:
    import ray

    init_ray(jobs, address)
    remote = ray.remote(num_cpus=1, max_retries=0)(execute)
    env = worker_env(1)
    pending = {remote.remote(t.fn, t.config, env): t for t in todo}
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            trial = pending.pop(ref)
            result, seconds = ray.get(ref)
            yield trial, result, seconds
