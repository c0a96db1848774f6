"""Notebooks → executed notebooks → self-contained HTML reports, and ``reports/index.html``
(docs/design.md §9).

Each stage has a notebook in ``notebooks/`` (kept in git without outputs) whose first code cell,
tagged ``parameters``, declares its papermill parameters: ``profile``, ``results_dir``,
``jobs``, ``backend`` and every knob of its stage's protocol, each ``None`` by default (the
profile's value). :func:`check_parameters` validates them against the protocol dataclass
before a kernel starts (a wrong name or type is a ValueError naming what is allowed).
:func:`execute_notebook` runs a notebook with papermill into ``reports/<name>.ipynb``;
:func:`export_html` turns it into ``reports/<name>.html`` (nbconvert's ``lab`` template, code
hidden, images embedded). :func:`write_index` renders ``templates/index.html.j2`` (jinja2,
autoescaped): the claims table, the regime map, both tables beside the paper's values
(``DataFrame.to_html``), the figures, the readings (Markdown by mistune) and the provenance.
"""

from __future__ import annotations

import ast
import base64
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mistune
import pandas as pd
from jinja2 import Environment, PackageLoader, StrictUndefined
from markupsafe import Markup, escape

import dppt.analysis.tables as tables
from dppt.analysis.agreement import FILE as AGREEMENT_FILE
from dppt.analysis.agreement import folder_side, paper_agreement, summary_table
from dppt.analysis.claims import results_root
from dppt.analysis.records import read_json, relative
from dppt.analysis.spread import compute_class_of
from dppt.io import REPO_ROOT, atomic_write, in_checkout, workspace_root
from dppt.reproduce.runs import list_runs, runs_dir
from dppt.reproduce.stages import STAGES

#: the stage notebooks: part of a checkout, not of the installed package (see notebook_path)
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
KERNEL = "dppt"  #: kernelspec installed into this environment if ``python3`` is not ours


# ------------------------------------------------------------------------------- parameters
def require_notebooks() -> Path:
    """The checkout's ``notebooks/`` folder, or a ValueError saying that reports need one.

    The notebooks are the reports' source and are edited in the repository; they are not
    package data, so an installed ``dppt`` (not a checkout) has none and says so before any
    work instead of failing after the stages ran.
    """
    if not in_checkout() or not NOTEBOOKS_DIR.is_dir():
        raise ValueError(
            "the reports need the stage notebooks (notebooks/*.ipynb), which ship with a "
            f"checkout of the dppt repository, not with the installed package "
            f"({REPO_ROOT / 'dppt'}): run them from a clone, or run the stages without "
            "reports (dppt reproduce --no-reports, reproduce(reports=False), run_stage)")
    return NOTEBOOKS_DIR


def notebook_path(name: str) -> Path:
    """The notebook ``notebooks/<name>.ipynb`` of the checkout (ValueError if there is none)."""
    path = require_notebooks() / f"{name}.ipynb"
    if not path.exists():
        names = sorted(p.stem for p in NOTEBOOKS_DIR.glob("*.ipynb"))
        raise ValueError(f"notebook must be one of {names}, got {name!r}")
    return path


def declared_parameters(name: str) -> dict[str, tuple[str, Any]]:
    """``{parameter: (annotation, default)}`` from the notebook's ``parameters`` cell."""
    import nbformat

    nb = nbformat.read(notebook_path(name), as_version=4)
    cells = [c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    if len(cells) != 1:
        raise ValueError(f"{name}.ipynb must have exactly one cell tagged 'parameters'")
    declared = {}
    for node in ast.parse(cells[0].source).body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            declared[node.target.id] = (ast.unparse(node.annotation),
                                        ast.literal_eval(node.value) if node.value else None)
    return declared


#: parameters every stage notebook declares besides its protocol's knobs
COMMON_PARAMETERS = ("profile", "results_dir", "jobs", "backend", "device", "precision")


def stage_of(notebook: str) -> str:
    """The stage a notebook reports (ValueError for a notebook of no stage)."""
    for stage in STAGES.values():
        if stage.notebook == notebook:
            return stage.name
    raise ValueError(f"notebook must be one of {[s.notebook for s in STAGES.values()]}, "
                     f"got {notebook!r}")


def allowed_parameters(notebook: str) -> tuple[str, ...]:
    """The parameters of a stage notebook: the common ones and its protocol's knobs."""
    from dppt.protocols import knob_names

    return (*COMMON_PARAMETERS, *(k for k in knob_names(stage_of(notebook)) if k != "profile"))


def _validate(notebook: str, values: Mapping[str, Any], allowed: Sequence[str]) -> None:
    """Names among ``allowed``, values valid for the stage's protocol (ValueError naming it)."""
    from dppt.hardware import resolve
    from dppt.protocols import make_protocol
    from dppt.reproduce.sweep import validate_execution

    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for notebook {notebook}.ipynb: "
                         f"allowed {list(allowed)}")
    results_dir = values.get("results_dir")
    if results_dir is not None and not isinstance(results_dir, str):
        raise ValueError(f"notebook parameter 'results_dir' of {notebook}.ipynb must be a str "
                         f"or None, got {results_dir!r}")
    validate_execution(values.get("jobs", 1), values.get("backend", "loky"))
    try:
        resolve(values.get("device"), values.get("precision"))
    except ValueError as err:
        raise ValueError(f"notebook {notebook}.ipynb: {err}") from err
    knobs = {k: v for k, v in values.items() if k not in COMMON_PARAMETERS}
    try:
        make_protocol(stage_of(notebook), values.get("profile", "paper"), **knobs)
    except ValueError as err:
        raise ValueError(f"notebook {notebook}.ipynb: {err}") from err


def check_parameters(name: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Validate papermill parameters of notebook ``name`` before a kernel starts.

    Names must be declared in the notebook's parameters cell (which declares its stage's
    protocol knobs, a test checks); values are validated against the protocol dataclass
    (types, allowed names) by :func:`dppt.protocols.make_protocol`. Errors name the parameter
    and what is allowed.
    """
    declared = declared_parameters(name)
    _validate(name, {k: v for k, (_, v) in declared.items()} | dict(values), list(declared))
    return dict(values)


def injected_names(namespace: Mapping[str, Any]) -> set[str]:
    """Names assigned by papermill's injected cell (source starting ``# Parameters``), read
    from IPython's input history, so an undeclared parameter is caught inside the kernel."""
    names: set[str] = set()
    for source in namespace.get("_ih", []) or []:
        if not isinstance(source, str) or not source.lstrip().startswith("# Parameters"):
            continue
        for node in ast.parse(source).body:
            targets = node.targets if isinstance(node, ast.Assign) else (
                [node.target] if isinstance(node, ast.AnnAssign) else [])
            names.update(t.id for t in targets if isinstance(t, ast.Name))
    return names


def notebook_parameters(name: str, namespace: Mapping[str, Any]) -> dict[str, Any]:
    """Inside a notebook: the declared parameters' current values, validated (including any
    parameter papermill injected that the notebook does not declare)."""
    allowed = allowed_parameters(name)
    missing = [k for k in allowed if k not in namespace]
    if missing:
        raise ValueError(f"notebook {name}.ipynb does not declare the parameter(s) {missing}")
    values = {k: namespace[k] for k in allowed}
    undeclared = injected_names(namespace) - set(allowed)
    _validate(name, values | {k: namespace[k] for k in undeclared}, allowed)
    return values


# -------------------------------------------------------------------------------- execution
def kernel_name() -> str:
    """A Jupyter kernel running this interpreter (so papermill uses this environment).

    ``python3`` qualifies when its spec launches ``python`` (jupyter_client substitutes
    ``sys.executable``) or this very interpreter; otherwise (e.g. a user-level spec pointing at
    another Python) a ``dppt`` kernelspec is installed into ``sys.prefix`` once.
    """
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    manager = KernelSpecManager()
    for name in ("python3", KERNEL):
        try:
            argv = manager.get_kernel_spec(name).argv
        except NoSuchKernel:
            continue
        if argv and (argv[0] in ("python", "python3") or
                     Path(argv[0]).resolve() == Path(sys.executable).resolve()):
            return name
    from ipykernel.kernelspec import install

    install(kernel_name=KERNEL, display_name="Python (dppt)", prefix=sys.prefix)
    return KERNEL


def execute_notebook(name: str, parameters: Mapping[str, Any], reports_dir: Path) -> Path:
    """Run notebook ``name`` with papermill into ``reports_dir/<name>.ipynb`` (atomically)."""
    import papermill

    parameters = check_parameters(name, parameters)
    reports_dir.mkdir(parents=True, exist_ok=True)
    output = reports_dir / f"{name}.ipynb"
    running = reports_dir / f".{name}.running.ipynb"
    try:
        papermill.execute_notebook(notebook_path(name), running, parameters=parameters,
                                   kernel_name=kernel_name(), cwd=str(NOTEBOOKS_DIR),
                                   progress_bar=False)
        os.replace(running, output)
    finally:
        running.unlink(missing_ok=True)
    return output


def export_html(notebook: Path, output: Path | None = None) -> Path:
    """A self-contained HTML report of an executed notebook: code hidden, images embedded."""
    from nbconvert import HTMLExporter

    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True,
                            exclude_output_prompt=True, embed_images=True)
    body, _ = exporter.from_filename(str(notebook))
    output = output or notebook.with_suffix(".html")
    return atomic_write(output, lambda p: p.write_text(body, encoding="utf-8"))


# ------------------------------------------------------------------------------------ index
class _Renderer(mistune.HTMLRenderer):
    """HTML with Markdown's ``#`` headings two levels down (a reading's title is an ``h3``)."""

    def heading(self, text: str, level: int, **attrs: Any) -> str:
        return f"<h{min(level + 2, 6)}>{text}</h{min(level + 2, 6)}>\n"


_markdown = mistune.create_markdown(renderer=_Renderer(escape=True), plugins=["table"])


def markdown_html(text: str) -> Markup:
    """Markdown (CommonMark, tables) as HTML by mistune; raw HTML in it is escaped."""
    return Markup(_markdown(text))


def _duration(value: Any) -> str:
    if not isinstance(value, int | float):
        return ""
    return f"{value / 60:.1f} min" if value >= 120 else f"{value:.0f} s"


TEMPLATES = Environment(loader=PackageLoader("dppt.reproduce", "templates"), autoescape=True,
                        undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)
TEMPLATES.filters["duration"] = _duration


@dataclass(frozen=True)
class Figure:
    """A figure as the page shows it (its caption is the template's)."""

    src: str  #: relative to the page, or a ``data:`` URI
    name: str  #: the file's name (the image's alt text)
    path: str  #: as records show it (:func:`dppt.reproduce.runs.relative`)
    label: str  #: what tells a glob's figures apart (the file name's first word), or ""


def _href(path: Path, page_dir: Path) -> str:
    """``path`` relative to the page (displays from disk in a checkout, keeps the page small)."""
    return Path(os.path.relpath(Path(path).resolve(), page_dir.resolve())).as_posix()


def _claims(results: Path | None, page_dir: Path) -> dict[str, Any] | None:
    """``<results>/claims.csv`` with each claim's evidence as links relative to the page."""
    path = None if results is None else results / "claims.csv"
    if path is None or not path.exists():
        return None
    rows = []
    for claim in pd.read_csv(path, dtype=str, keep_default_na=False).to_dict("records"):
        links = []
        for item in (e for e in claim["evidence"].split("; ") if e):
            target, _, anchor = item.partition("#")
            links.append((_href(results.parent / target, page_dir) +
                          (f"#{anchor}" if anchor else ""), item))
        rows.append(claim | {"links": links, "css": claim["verdict"].replace(" ", "-")})
    return {"rows": rows, "path": relative(path)}


def _agreement(results: Path | None, dirs: Mapping[str, Path]) -> dict[str, Any] | None:
    """The paper agreement's counts (:func:`dppt.analysis.agreement.summary_table`) of the stage
    outputs, and where its cells are; None without the reaching or robot-task outputs."""
    if not any((Path(dirs[s]) / "evaluation.csv").exists() for s in ("reaching", "robot_tasks")):
        return None
    home = results if results is not None else Path(dirs["reaching"]).parent
    cells = paper_agreement(folder_side(home, dirs))
    return {"table": Markup(summary_table(cells).reset_index().to_html(index=False, border=0)),
            "path": relative(home / AGREEMENT_FILE)}


def _verification(path: Path, dirs: Mapping[str, Path]) -> dict[str, Any] | None:
    """``verification.json`` (``dppt verify``) as agreed / total per output, its outcome
    (identical, agrees within intervals, disagrees), the compute classes of both sides, and the
    stages that finished after it was written (it then shows an earlier run); None without
    one."""
    record = read_json(path)
    if not record or not isinstance(record.get("outputs"), dict):
        return None
    rows = [{"output": name, "agreed": out.get("agreed"), "total": out.get("total"),
             "note": out.get("skipped", "" if out.get("passes") else "below the threshold")}
            for name, out in record["outputs"].items()]
    finished = {s: (read_json(Path(d) / "provenance.json") or {}).get("finished")
                for s, d in dirs.items()}
    stale = [s for s, info in record.get("reproduction", {}).get("stages", {}).items()
             if finished.get(s) not in (None, info.get("finished"))]
    classes = sorted({(str(a), str(b)) for a, b in record.get("compute_classes", {}).values()})
    outcome = record.get("outcome") or ("agrees" if record.get("agrees") else "disagrees")
    return {"table": Markup(pd.DataFrame(rows).to_html(index=False, border=0)),
            "agrees": record.get("agrees"), "same_machine": record.get("same_machine"),
            "outcome": outcome, "classes": "; ".join(
                f"computed in {b}, the reference in {a}" for a, b in classes),
            "source": record.get("reference", {}).get("source"), "path": relative(path),
            "changed": ", ".join(c.get("claim", "") for c in record.get("verdicts_changed", [])),
            "stale": stale}


def _family_table(models: pd.DataFrame) -> pd.DataFrame:
    from dppt.experiments.behavior_study import family_table  # torch and MuJoCo: imported late

    return family_table(models)


def _tables(dirs: Mapping[str, Path]) -> dict[str, Markup]:
    """``{"<stage>/<file>": HTML}``: each stage table that exists, beside the paper's values."""
    refs = dirs["reaching"] / "references.csv"
    views = {"reaching/table1.csv": lambda table: tables.table1_beside_paper(
                 table, pd.read_csv(refs) if refs.exists() else None),
             "robot_tasks/table2.csv": tables.table2_beside_paper,
             "robot_tasks/diagnosis.csv": tables.diagnosis_summary,
             "robot_tasks/efficiency_summary.csv": tables.efficiency_summary,
             "perception/summary.csv": tables.perception_summary,
             "behavior/summary.csv": tables.behavior_summary,
             "behavior_study/models.csv": _family_table}
    shown = {}
    for key, view in views.items():
        stage, name = key.split("/")
        if (dirs[stage] / name).exists():
            shown[key] = Markup(view(pd.read_csv(dirs[stage] / name)).to_html(border=0,
                                                                                na_rep=""))
    return shown


def _stages(dirs: Mapping[str, Path], reports_dir: Path, skipped: Mapping[str, str]) -> Markup:
    """Each stage's report link and provenance (profile, commit, compute class, trials, times)
    as a table. The class (:func:`dppt.hardware.compute_class`) is the precision and
    instruction set the stage computed in (``device/precision/torch capability`` for a stage
    recorded before the class was)."""

    rows = []
    for stage in STAGES.values():
        prov = read_json(dirs[stage.name] / "provenance.json") or {}
        sweep = prov.get("sweep", {})
        report = (Markup('<a href="{0}.html">{0}.html</a>').format(stage.notebook)
                  if (reports_dir / f"{stage.notebook}.html").exists() else "")
        rows.append({"stage": stage.name, "report": report, "profile": prov.get("profile", ""),
                     "commit": str(prov.get("git_commit", ""))[:12],
                     "computed in": compute_class_of(prov) or "",
                     "trials": sweep.get("trials", ""), "cached": sweep.get("cached", ""),
                     "compute": _duration(sweep.get("compute_seconds")),
                     "wall": _duration(sweep.get("wall_seconds")),
                     "finished": prov.get("finished", ""),
                     "note": skipped.get(stage.name) or ("" if prov else "not run")})
    frame = pd.DataFrame(rows).set_index("stage").map(escape)  # escaped here, links kept
    return Markup(frame.to_html(escape=False, border=0))


def write_index(stage_dirs: Mapping[str, Path] | Path, reports_dir: Path,
                run: Mapping[str, Any] | None = None, embed_images: bool = False,
                runs: Path | None = None, results: Path | None = None) -> Path:
    """Write ``reports_dir/index.html`` from the stage outputs in ``stage_dirs``
    (``templates/index.html.j2``).

    ``stage_dirs`` maps a stage to its output folder (a single folder means
    ``<folder>/<stage>`` for every stage). ``runs`` (default ``<workspace>/runs``) is listed at the
    end: every ablation run on this machine, with the knobs it changed. A stage missing from
    ``stage_dirs`` is read from ``<workspace>/results/<stage>`` (:func:`dppt.io.workspace_root`).
    ``results`` is the folder holding ``claims.csv`` and ``verification.json`` (default: the
    folder holding the stage folders when they share one; none for ablations under ``runs/``).

    The page opens with the claims table (verdicts colour-coded, evidence linked relative to
    the page), the agreement with the paper per table (:mod:`dppt.analysis.agreement`), ``dppt
    verify``'s agreed / total per output when ``<results>/verification.json`` (else
    ``reports_dir/verification.json``) exists, the regime map (heatmaps, ``reading.md``, a
    link to ``regimes.html``); then both tables beside the paper's values, every figure, links to
    the stage reports and provenance. Figures are linked relative to the page (``../results/...``:
    they display when the page is opened from disk in a checkout and keep the page small in git),
    or embedded as base64 with ``embed_images`` for a page that stands alone. ``run`` is
    ``reproduce``'s record. What is missing says why (``run["skipped"]``, or not run yet).
    """
    run = dict(run or {})
    skipped = run.get("skipped", {})
    if isinstance(stage_dirs, str | Path):
        stage_dirs = {name: Path(stage_dirs) / name for name in STAGES}
    dirs = {name: Path(stage_dirs.get(name, workspace_root() / "results" / name))
            for name in STAGES}
    results = Path(results) if results is not None else results_root(dirs)

    def figures(stage: str, pattern: str) -> list[Figure]:
        return [Figure("data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()
                       if embed_images else _href(path, reports_dir), path.name, relative(path),
                       path.stem.split("_")[0] if "*" in pattern else "")
                for path in sorted(dirs[stage].glob(pattern))]

    def reading(stage: str, title: bool = True) -> Markup:
        path = dirs[stage] / "reading.md"
        if not path.exists():
            return Markup()
        lines = path.read_text(encoding="utf-8").splitlines()
        return markdown_html("\n".join(x for x in lines if title or not x.startswith("# ")))

    frame = list_runs(runs or runs_dir())
    page = TEMPLATES.get_template("index.html.j2").render(
        run=run, figures=figures, reading=reading,
        why={s: skipped.get(s) or f"stage {s} has not been run" for s in STAGES},
        reports=[(f"{s.notebook}.html", s.title) for s in STAGES.values()
                 if (reports_dir / f"{s.notebook}.html").exists()],
        regimes_report=(reports_dir / "regimes.html").exists(),
        claims=_claims(results, reports_dir), agreement=_agreement(results, dirs),
        tables=_tables(dirs),
        verification=_verification((results or reports_dir) / "verification.json", dirs),
        stages=_stages(dirs, reports_dir, skipped),
        runs=None if frame.empty else Markup(frame.to_html(index=False, border=0)))
    return atomic_write(reports_dir / "index.html", lambda p: p.write_text(page, "utf-8"))


def verify_reproduction(path: str | Path | None = None, reference: str | Path | None = None,
                        out: str | Path | None = None, min_agreement: float | None = None
                        ) -> tuple[dict[str, Any], Path]:
    """``dppt verify``: locate both sides, compare (:func:`dppt.analysis.verify.verify`), write
    ``verification.json`` (default: into the reproduction's results folder, or its reports or
    stage folder) and re-render the reproduction's index, when it has one, so that its
    verification section is this one.

    ``min_agreement`` None is :data:`~dppt.analysis.verify.MIN_AGREEMENT`. Returns the record
    and where it was written. ValueError (before any file is written) when either side holds no
    results or ``min_agreement`` is not in [0, 1].
    """
    from dppt.analysis import verify

    side = verify.locate(path)
    record = verify.verify(side, verify.reference_side(reference), verify.MIN_AGREEMENT
                           if min_agreement is None else min_agreement)
    written = verify.write_verification(record, Path(out) if out is not None
                                        else Path(side.home) / verify.VERIFICATION)
    if out is None and side.reports is not None and (side.reports / "provenance.json").is_file():
        run = read_json(side.reports / "provenance.json") or {}
        write_index(side.stage_dirs, side.reports, run, results=side.results)
    return record, written

