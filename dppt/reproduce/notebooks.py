"""The stage notebooks' papermill parameters and their execution into reports (docs/design.md
§9, *Notebooks*).

Each stage has a notebook in ``notebooks/`` (kept in git without outputs) whose first code cell,
tagged ``parameters``, declares its papermill parameters: ``profile``, ``results_dir``,
``jobs``, ``backend`` and every knob of its stage's protocol, each ``None`` by default (the
profile's value). :func:`check_parameters` validates them against the protocol dataclass
before a kernel starts (a wrong name or type is a ValueError naming what is allowed).
:func:`execute_notebook` runs a notebook with papermill into ``reports/<name>.ipynb``;
:func:`export_html` turns it into ``reports/<name>.html`` (nbconvert's ``lab`` template, code
hidden, images embedded).
"""

from __future__ import annotations

import ast
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dppt.io import REPO_ROOT, atomic_write, in_checkout
from dppt.protocols import make_protocol
from dppt.reproduce.stages import STAGES

#: the stage notebooks: part of a checkout, not of the installed package (see notebook_path)
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
KERNEL = "dppt"  #: kernelspec installed into this environment if ``python3`` is not ours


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
