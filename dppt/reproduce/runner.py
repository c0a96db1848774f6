"""``run_stage`` (one stage, cached and resumable) and ``reproduce`` (everything, then reports).

``reproduce`` validates the whole request first (stage names, profile, backend, jobs, every
stage's options and every notebook's parameters) and raises a ValueError naming the bad
parameter and the allowed values before any work starts or any file is written. It then runs
the stages in dependency order (behaviour → perception → reaching → robot tasks), executes each
stage's notebook with papermill, exports the HTML reports and writes ``reports/index.html``.
The notebooks call :func:`run_stage` with the same parameters, so during a reproduction they only
load the finished trials.
"""

from __future__ import annotations

import shlex
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from dppt.io import REPO_ROOT, git_commit, machine, write_json
from dppt.reproduce import stages as _stages
from dppt.reproduce.stages import STAGES, StageOutput, get_stage
from dppt.reproduce.sweep import run_trials, validate_execution


class StageUnavailable(ValueError):
    """A stage whose code is not in this checkout yet."""


def _up_to_date(stage: _stages.Stage, output: StageOutput, out: Path) -> dict[str, Any] | None:
    """The provenance on disk if ``out`` already holds this exact sweep's outputs, else None."""
    from dppt.reproduce.report import read_json

    written = read_json(out / "provenance.json")
    if not written or written.get("sweep", {}).get("key") != output.provenance["sweep"]["key"]:
        return None
    if not all((out / name).exists() for name in stage.expected_files(output)):
        return None
    return written


def run_stage(name: str, profile: str = "paper", out: str | Path | None = None, jobs: int = 1,
              backend: str = "loky", progress: bool = True, ray_address: str | None = None,
              **options: Any) -> StageOutput:
    """Run (or load) every trial of a stage and write its tables and figures under ``out``.

    ``out`` defaults to ``<repo>/results/<name>``; ``options`` are the stage's own (e.g.
    ``trials``, ``algorithms`` for reaching; see ``STAGES[name].options``). Finished trials are
    loaded from the cache; if none had to run and ``out`` already holds this sweep's outputs,
    nothing is rewritten. Returns the tables, the provenance and the files written.
    """
    stage, trials = _validated_stage(name, profile, options)
    validate_execution(jobs, backend)
    out = Path(out) if out is not None else REPO_ROOT / "results" / name
    _stages.LIBRARY_PROGRESS["enabled"] = progress and jobs == 1 and backend == "loky"
    try:
        trials, extra = stage.prepare(trials, options)
        sweep = run_trials(trials, jobs, backend, progress, f"{name} trials", ray_address)
    finally:
        _stages.LIBRARY_PROGRESS["enabled"] = False
    output = stage.assemble(sweep, profile, options, extra)
    output.sweep = sweep
    written = None if sweep.ran else _up_to_date(stage, output, out)
    if written is None:
        stage.write(output, out)
    else:
        output.provenance = written
    return output


def _validated_stage(name: str, profile: str, options: Mapping[str, Any]
                     ) -> tuple[_stages.Stage, list]:
    stage = get_stage(name)
    if reason := stage.missing():
        raise StageUnavailable(f"stage {name!r} cannot run yet: {reason}")
    stage.check_options(dict(options))
    return stage, stage.plan(profile, **options)


@dataclass
class Request:
    """A validated reproduction: which stages run with which options, and which are skipped."""

    profile: str
    stages: list[str]
    options: dict[str, dict[str, Any]]
    skipped: dict[str, str]
    jobs: int
    backend: str


def validate(profile: str = "paper", only: Sequence[str] | None = None, jobs: int = 1,
             backend: str = "loky", stage_options: Mapping[str, Mapping[str, Any]] | None = None,
             reports: bool = True) -> Request:
    """Check a whole reproduction request before any work (ValueError naming the parameter).

    Without ``only``, stages whose code is not in this checkout are skipped with a warning;
    a stage named in ``only`` must be runnable.
    """
    if profile not in _stages.PROFILES:
        raise ValueError(f"profile must be one of {_stages.PROFILES}, got {profile!r}")
    validate_execution(jobs, backend)
    if only is not None and (isinstance(only, str) or not only):
        raise ValueError(f"only must be a non-empty list of {tuple(STAGES)}, got {only!r}")
    for name in only or ():
        get_stage(name)
    stage_options = {k: dict(v) for k, v in (stage_options or {}).items()}
    for name in stage_options:
        get_stage(name)
    names = [n for n in STAGES if only is None or n in only]
    chosen, skipped = [], {}
    for name in names:
        reason = STAGES[name].missing()
        if reason and only is not None:
            raise StageUnavailable(f"stage {name!r} cannot run yet: {reason}")
        if reason:
            skipped[name] = reason
            continue
        _validated_stage(name, profile, stage_options.get(name, {}))
        if reports:
            from dppt.reproduce.report import check_parameters

            check_parameters(STAGES[name].notebook, _notebook_parameters(
                name, profile, Path("results") / name, stage_options.get(name, {})))
        chosen.append(name)
    return Request(profile, chosen, {n: stage_options.get(n, {}) for n in chosen}, skipped,
                   jobs, backend)


def _notebook_parameters(name: str, profile: str, results_dir: Path,
                         options: Mapping[str, Any]) -> dict[str, Any]:
    """A notebook's papermill parameters: the stage's run, read back from the cache."""
    values = {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()}
    return {"profile": profile, "results_dir": str(results_dir), **values}


def reproduce(profile: str = "paper", only: Sequence[str] | None = None, jobs: int = 1,
              backend: str = "loky", out: str | Path | None = None, reports: bool = True,
              progress: bool = True, ray_address: str | None = None,
              stage_options: Mapping[str, Mapping[str, Any]] | None = None,
              command: str | None = None) -> dict[str, Any]:
    """Run the stages, then (``reports``) the notebooks, HTML reports and index.

    Results go to ``<out>/results/<stage>/``, reports to ``<out>/reports/`` (``out`` defaults
    to the repository). ``stage_options`` maps a stage to its options (as in :func:`run_stage`;
    they are passed to its notebook too). Returns the run record written to
    ``reports/provenance.json``.
    """
    request = validate(profile, only, jobs, backend, stage_options, reports)
    for name, reason in request.skipped.items():
        warnings.warn(f"skipping stage {name!r}: {reason}", RuntimeWarning, stacklevel=2)
    root = Path(out) if out is not None else REPO_ROOT
    results, reports_dir = root / "results", root / "reports"
    started, start = time.strftime("%Y-%m-%dT%H:%M:%S%z"), time.perf_counter()
    steps = request.stages + (["reports"] if reports else [])
    bar = tqdm(steps, desc="reproduce", unit="stage", disable=not progress)
    record: dict[str, Any] = {
        "command": command or shlex.join(["dppt", "reproduce", *sys.argv[2:]]),
        "profile": profile, "stages": {}, "skipped": request.skipped,
        "jobs": jobs, "backend": backend, "started": started}
    for name in request.stages:
        bar.set_postfix_str(name)
        t = time.perf_counter()
        output = run_stage(name, profile, results / name, jobs, backend, progress, ray_address,
                           **request.options[name])
        record["stages"][name] = {"seconds": round(time.perf_counter() - t, 3),
                                  "trials": len(output.sweep.trials),
                                  "cached": output.sweep.cached}
        bar.update()
    if reports:
        from dppt.reproduce.report import execute_notebook, export_html, write_index

        bar.set_postfix_str("notebooks")
        t = time.perf_counter()
        for name in request.stages:
            notebook = STAGES[name].notebook
            parameters = _notebook_parameters(name, profile, (results / name).resolve(),
                                              request.options[name])
            export_html(execute_notebook(notebook, parameters, reports_dir))
        record["reports_seconds"] = round(time.perf_counter() - t, 3)
    record.update({"duration_seconds": round(time.perf_counter() - start, 3),
                   "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "git_commit": git_commit(), "machine": machine()})
    if reports:
        write_json(reports_dir / "provenance.json", record)
        write_index(results, reports_dir, record)
        bar.update()
    bar.close()
    return record
