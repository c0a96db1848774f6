"""``run_stage`` (one stage's protocol, cached and resumable) and ``reproduce`` (everything)
(docs/design.md §9, *Reproduction*).

- :func:`run_stage`, the one path from a protocol to its tables (command line, notebooks,
  :func:`reproduce`): build the protocol (:func:`dppt.protocols.make_protocol`), plan its
  trials, train or load their models, run the unfinished trials (:mod:`dppt.reproduce.sweep`),
  assemble and write the tables to ``out`` (default :func:`dppt.reproduce.runs.default_out`).
- :func:`stage_results` (the notebooks'): read the outputs of the protocol asked wherever they
  were made (:mod:`dppt.reproduce.reading`), run the stage only if they are missing or on
  ``rerun``; :func:`dppt.reproduce.outputs.read_stage` checks them against their provenance.
- :func:`reproduce`: validate the whole request (:func:`validate`), run the stages in
  dependency order, execute each stage's notebook with papermill, export the HTML reports,
  write the index and the run record; ``reports=True`` needs a checkout.

Bad input is a ValueError naming the parameter, an unwritable folder a
:class:`dppt.io.StorageError`, both before any work.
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

from dppt.analysis.records import read_json, relative
from dppt.io import (
    cache_dir,
    cache_location,
    config_hash,
    ensure_writable,
    git_commit,
    in_checkout,
    machine,
    remove_stale_temporaries,
    set_progress,
    workspace_root,
    write_json,
)
from dppt.protocols import PROFILES, is_reference, make_protocol, protocol_dict
from dppt.reproduce.outputs import StageResults, existing_results, read_stage
from dppt.reproduce.reading import matching_provenance
from dppt.reproduce.runs import OutputError, check_outputs, default_out, runs_dir
from dppt.reproduce.stages import STAGES, Stage, StageOutput, get_stage
from dppt.reproduce.sweep import run_trials, validate_execution


class StageUnavailable(ValueError):
    """A stage whose code is not installed in this environment."""


def _up_to_date(stage: Stage, output: StageOutput, out: Path) -> dict[str, Any] | None:
    """The provenance on disk if ``out`` already holds this exact sweep's outputs, intact (as
    :func:`check_outputs` finds them), else None (then they are written again)."""
    written = read_json(out / "provenance.json")
    if not written or written.get("sweep", {}).get("key") != output.provenance["sweep"]["key"]:
        return None
    if "outputs" not in written:  # written before digests were recorded
        return None
    try:
        check_outputs(out, written)
    except OutputError as err:
        warnings.warn(f"rewriting the outputs in {out}: {err}", RuntimeWarning, stacklevel=3)
        return None
    if not all((out / name).exists() for name in stage.expected_files(output)):
        return None
    return written


def prepare_folders(*outs: Path) -> list[Path]:
    """Create the output folders and the cache and check each can be written (a probe file),
    before any work: :class:`dppt.io.StorageError` naming the folder otherwise. Also removes
    the temp files that killed writes left in the output folders. Returns the folders it
    created, deepest first."""
    folders = [Path(out) for out in outs]
    created = [p for f in (*folders, cache_location()) for p in (f, *f.parents)
               if not p.exists()]
    for out in folders:
        ensure_writable(out, "the output folder")
        remove_stale_temporaries(out)
    ensure_writable(cache_dir(), "the cache, $DPPT_CACHE")
    return sorted(set(created), key=lambda p: len(p.parts), reverse=True)


def remove_empty(folders: Sequence[Path]) -> None:
    """Remove those of ``folders`` (deepest first, as :func:`prepare_folders` lists them) that
    are empty: what a refused request created."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            pass


def _stage(name: str) -> Stage:
    stage = get_stage(name)
    if reason := stage.missing():
        raise StageUnavailable(f"stage {name!r} cannot run: {reason}")
    return stage


def plan_stage(name: str, profile: str = "paper", **knobs: Any) -> tuple[Stage, Any, list]:
    """Validate a stage's protocol (ValueError naming a bad knob) and plan its trials."""
    stage = _stage(name)
    protocol = make_protocol(name, profile, **knobs)
    return stage, protocol, stage.plan(protocol)


def run_stage(name: str, profile: str = "paper", out: str | Path | None = None, jobs: int = 1,
              backend: str = "loky", progress: bool = True, ray_address: str | None = None,
              **knobs: Any) -> StageOutput:
    """Run (or load) every trial of a stage's protocol and write its tables and figures.

    ``knobs`` are the fields of the stage's protocol (``dppt.protocols``; None: the profile's
    value). ``out`` defaults to :func:`default_out`. A ``serial`` stage runs its trials one at a
    time in this process whatever ``jobs``. Finished trials are loaded from the cache;
    if none had to run and ``out`` already holds this sweep's outputs, nothing is rewritten.
    Returns the tables, the provenance and where they were written (``output.out``).
    Bad knobs raise a ValueError and an unwritable ``out`` or cache a
    :class:`dppt.io.StorageError`, both before any work.
    """
    stage = _stage(name)
    protocol = make_protocol(name, profile, **knobs)
    validate_execution(jobs, backend)
    out = Path(out) if out is not None else default_out(name, protocol)
    created = prepare_folders(out)  # in seconds, before the imports and the plan
    try:
        trials = stage.plan(protocol)
    except BaseException:  # a protocol the plan refuses: leave no folder behind
        remove_empty(created)
        raise
    jobs = 1 if stage.serial and backend == "loky" else jobs
    set_progress(progress and jobs == 1 and backend == "loky")
    try:
        trials, extra = stage.prepare(trials, progress, jobs, backend, ray_address)
        extra |= stage.precompute(trials, jobs, backend, ray_address, progress)
        sweep = run_trials(trials, jobs, backend, progress, f"{name} trials", ray_address)
    finally:
        set_progress(False)
    output = stage.assemble(sweep, protocol, extra)
    output.sweep, output.out = sweep, out
    written = None if sweep.ran else _up_to_date(stage, output, out)
    if written is None:
        stage.write(output, out)
    else:
        output.provenance = written
    return output


def stage_results(name: str, profile: str = "paper", results_dir: str | Path | None = None,
                  jobs: int = 1, backend: str = "loky", progress: bool = False,
                  rerun: bool = False, **knobs: Any) -> StageResults:
    """A stage's outputs for a protocol, *read* when ``results_dir`` (default
    :func:`default_out`) holds this stage's outputs for this protocol, whatever commit,
    device, precision or CPU made them (:func:`dppt.reproduce.reading.matching_provenance`);
    *run* by :func:`run_stage` (finished trials from the cache) when they are missing, are
    another protocol's, or ``rerun`` is True.

    The notebooks call this: the committed results are read on any machine, without planning
    a trial, and a changed knob (another protocol, another folder) runs. Outputs that are
    listed but cut or altered are an :class:`OutputError`; ``rerun`` writes them again. The
    result's ``banner`` says who made them and whether this checkout or machine would
    compute them differently.
    """
    protocol = make_protocol(name, profile, **knobs)  # a bad knob: ValueError, before any work
    validate_execution(jobs, backend)
    out = Path(results_dir) if results_dir is not None else default_out(name, protocol)
    if not rerun and matching_provenance(name, protocol, out) is not None:
        try:
            return read_stage(name, out)
        except OutputError as err:
            raise OutputError(f"{err}; rerun=True writes them again") from err
    output = run_stage(name, profile, out, jobs, backend, progress, **knobs)
    results = read_stage(name, output.out)
    results.ran = True
    return results


#: notebook parameters that choose between reading and running, not part of the protocol
READING_PARAMETERS = ("rerun",)


def notebook_stage(name: str, namespace: Mapping[str, Any]) -> Any:
    """Inside a notebook: validate its parameters, then read (or run) its stage's outputs.

    Returns :class:`StageResults`: ``tables``, ``provenance``, ``out``, ``banner``. Besides
    the declared parameters (:func:`dppt.reproduce.notebooks.notebook_parameters`) the notebook
    has ``rerun`` (default False: read the outputs when they exist, :func:`stage_results`),
    a plain assignment in its ``parameters`` cell, so the protocol's checks never see it.
    """
    from dppt.hardware import set_requested
    from dppt.reproduce.notebooks import (
        COMMON_PARAMETERS,
        allowed_parameters,
        injected_names,
        notebook_parameters,
        stage_of,
    )

    rerun = namespace.get("rerun", False)
    if not isinstance(rerun, bool):
        raise ValueError(f"notebook parameter 'rerun' of {name}.ipynb must be True or False, "
                         f"got {rerun!r}")
    allowed = [*allowed_parameters(name), *READING_PARAMETERS]
    unknown = sorted(injected_names(namespace) - set(allowed))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for notebook {name}.ipynb: "
                         f"allowed {allowed}")
    params = notebook_parameters(name, {k: v for k, v in namespace.items() if k != "_ih"})
    set_requested(params["device"], params["precision"])  # None: the environment's (auto)
    knobs = {k: v for k, v in params.items() if k not in COMMON_PARAMETERS}
    return stage_results(stage_of(name), params["profile"], params["results_dir"],
                         params["jobs"], params["backend"], rerun=rerun, **knobs)


# ---------------------------------------------------------------------------- reproduction
@dataclass
class Request:
    """A validated reproduction: which stages run with which knobs, and where."""

    profile: str
    stages: list[str]
    knobs: dict[str, dict[str, Any]]
    skipped: dict[str, str]
    jobs: int
    backend: str
    outs: dict[str, Path]
    reports_dir: Path


def validate(profile: str = "paper", only: Sequence[str] | None = None, jobs: int = 1,
             backend: str = "loky", stage_knobs: Mapping[str, Mapping[str, Any]] | None = None,
             reports: bool = True, out: str | Path | None = None) -> Request:
    """Check a whole reproduction request before any work (ValueError naming the parameter).

    Without ``only``, stages whose code is not installed are skipped with a warning; a stage
    named in ``only`` must be runnable.
    """
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {tuple(PROFILES)}, got {profile!r}")
    validate_execution(jobs, backend)
    if reports:
        from dppt.reproduce.notebooks import require_notebooks

        require_notebooks()  # an installed dppt has no notebooks: say so before any work
    if only is not None and (isinstance(only, str) or not only):
        raise ValueError(f"only must be a non-empty list of {tuple(STAGES)}, got {only!r}")
    for name in [*(only or ()), *(stage_knobs or {})]:
        get_stage(name)
    knobs = {k: dict(v) for k, v in (stage_knobs or {}).items()}
    chosen, skipped, outs, protocols = [], {}, {}, {}
    for name in STAGES:
        if only is not None and name not in only:
            continue
        reason = STAGES[name].missing()
        if reason and only is not None:
            raise StageUnavailable(f"stage {name!r} cannot run: {reason}")
        if reason:
            skipped[name] = reason
            continue
        _, protocols[name], _ = plan_stage(name, profile, **knobs.get(name, {}))
        outs[name] = (Path(out) / "results" / name if out is not None
                      else default_out(name, protocols[name]))
        if reports:
            from dppt.reproduce.notebooks import check_parameters

            check_parameters(STAGES[name].notebook, notebook_parameters(
                profile, outs[name], knobs.get(name, {})))
        chosen.append(name)
    if out is not None:
        reports_dir = Path(out) / "reports"
    elif all(is_reference(p) for p in protocols.values()):
        reports_dir = workspace_root() / "reports"
    else:
        key = config_hash({n: protocol_dict(p) for n, p in protocols.items()}, length=12)
        reports_dir = runs_dir() / "reports" / f"{profile}-{key}"
    return Request(profile, chosen, {n: knobs.get(n, {}) for n in chosen}, skipped, jobs,
                   backend, outs, reports_dir)


def notebook_parameters(profile: str, results_dir: Path, knobs: Mapping[str, Any]
                        ) -> dict[str, Any]:
    """A notebook's papermill parameters: the stage's protocol and where its outputs are."""
    values = {k: list(v) if isinstance(v, tuple) else v for k, v in knobs.items()}
    return {"profile": profile, "results_dir": str(results_dir), **values}


def reproduce(profile: str = "paper", only: Sequence[str] | None = None, jobs: int = 1,
              backend: str = "loky", out: str | Path | None = None, reports: bool = True,
              progress: bool = True, ray_address: str | None = None,
              stage_knobs: Mapping[str, Mapping[str, Any]] | None = None,
              command: str | None = None, reuse_outputs: bool = False) -> dict[str, Any]:
    """Run the stages, then (``reports``) the notebooks, HTML reports and index.

    Each stage's results go to :func:`default_out` (or ``<out>/results/<stage>/``), the reports
    to ``reports/`` for the reference run (or ``<out>/reports/``, else ``runs/reports/...``).
    ``stage_knobs`` maps a stage to its protocol's knobs (passed to its notebook too). A stage
    recomputes what the cache lacks, whatever outputs its folder holds; with
    ``reuse_outputs``, a stage whose folder holds intact outputs of its protocol
    (:func:`existing_results`, whatever code or hardware made them) is read instead (its
    record says ``reused``). Returns the run record written to ``<reports>/provenance.json``.
    """
    created = prepare_folders(*([Path(out)] if out is not None else []))  # before the imports
    try:
        request = validate(profile, only, jobs, backend, stage_knobs, reports, out)
    except BaseException:  # a refused request: leave no folder behind
        remove_empty(created)
        raise
    prepare_folders(*request.outs.values(), *([request.reports_dir] if reports else []))
    for name, reason in request.skipped.items():
        warnings.warn(f"skipping stage {name!r}: {reason}", RuntimeWarning, stacklevel=2)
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
        found = existing_results(name, make_protocol(name, profile, **request.knobs[name]),
                                 request.outs[name]) if reuse_outputs else None
        if found is not None:
            record["stages"][name] = {"seconds": round(time.perf_counter() - t, 3),
                                      "trials": found.provenance.get("sweep", {}).get("trials", 0),
                                      "cached": 0, "out": relative(request.outs[name]),
                                      "reused": found.provenance.get("git_commit", "unknown")}
            bar.update()
            continue
        output = run_stage(name, profile, request.outs[name], jobs, backend, progress,
                           ray_address, **request.knobs[name])
        record["stages"][name] = {"seconds": round(time.perf_counter() - t, 3),
                                  "trials": len(output.sweep.trials),
                                  "cached": output.sweep.cached,
                                  "out": relative(request.outs[name])}
        bar.update()
    from dppt.analysis.agreement import write_paper_agreement
    from dppt.analysis.claims import results_root, write_claims

    results = results_root(request.outs)
    if results is not None:  # the claims and the paper agreement (dppt.analysis) of these results
        record["claims"] = relative(write_claims(results, request.outs))
        record["paper_agreement"] = relative(write_paper_agreement(results, request.outs))
    if reports:
        from dppt.reproduce.notebooks import execute_notebook, export_html
        from dppt.reproduce.report import write_index

        bar.set_postfix_str("notebooks")
        t = time.perf_counter()
        for name in request.stages:
            parameters = notebook_parameters(profile, request.outs[name].resolve(),
                                             request.knobs[name])
            export_html(execute_notebook(STAGES[name].notebook, parameters,
                                         request.reports_dir))
        record["reports_seconds"] = round(time.perf_counter() - t, 3)
    record.update({"duration_seconds": round(time.perf_counter() - start, 3),
                   "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "git_commit": git_commit(), "machine": machine()})
    if reports:
        write_json(request.reports_dir / "provenance.json", record)
        write_index(request.outs, request.reports_dir, record, results=results)
        # the reference run in a checkout: the README's tables
        if in_checkout() and request.reports_dir == workspace_root() / "reports":
            from dppt.reproduce.readme import update_readme

            update_readme(stage_dirs=request.outs)
        record["reports_dir"] = str(request.reports_dir)
        bar.update()
    bar.close()
    return record
