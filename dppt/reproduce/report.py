"""Notebooks → executed notebooks → self-contained HTML reports, and the ``reports/index.html``.

Each stage has a notebook in ``notebooks/`` (kept in git without outputs by nbstripout) whose
first code cell, tagged ``parameters``, declares its papermill parameters: ``profile``,
``results_dir``, ``jobs``, ``backend`` and every knob of its stage's protocol
(:mod:`dppt.protocols`), each ``None`` by default (the profile's value)::

    profile: str = "paper"  # tiny, quick or paper
    max_kl: Optional[float] = None  # TRPO's KL step size (None: the profile's)

:func:`check_parameters` validates values against the protocol dataclass (a wrong name or type
is a ValueError naming the parameter and what is allowed) before a kernel starts, and the
notebook's setup cell (:func:`dppt.reproduce.notebook_stage`) checks them again inside the
kernel, including a parameter papermill injected that the notebook does not declare, before any
work.
:func:`execute_notebook` runs a notebook with papermill into ``reports/<name>.ipynb`` and
:func:`export_html` turns it into ``reports/<name>.html`` with the code hidden and every image
embedded. :func:`write_index` writes one page that opens with the claims table
(:mod:`dppt.reproduce.claims`) and the regime map, then both tables beside the paper's values,
every figure (linked relative to the page, or embedded), links to the reports and provenance.
"""

from __future__ import annotations

import ast
import base64
import html
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

import dppt.reproduce.tables as tables
from dppt.io import REPO_ROOT, atomic_write, in_checkout, workspace_root
from dppt.reproduce.claims import results_root
from dppt.reproduce.runs import list_runs, read_json, relative, runs_dir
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
CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1240px;
margin:1.5em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #ddd;padding-bottom:.2em;
margin-top:1.6em}table{border-collapse:collapse;margin:.6em 0;font-size:.88em}
th,td{border:1px solid #ccc;padding:.25em .55em;text-align:right}th{background:#f4f4f4}
td:first-child,th:first-child{text-align:left}.meta{color:#555;font-size:.92em}
.missing{color:#a33}.grid{display:grid;grid-template-columns:repeat(2,minmax(0,1fr));gap:1em}
figure{margin:.6em 0}figure img{width:100%;border:1px solid #eee}
figcaption{color:#555;font-size:.85em}nav a{margin-right:1em}
table.claims td{text-align:left;vertical-align:top}.verdict{font-weight:600;white-space:nowrap}
.reproduced{background:#d8f0d8}.in-some-regimes{background:#fff0c2}
.not-reproduced{background:#f7d4d4}.not-measured{background:#eee;color:#555}
"""


def _missing(what: str, stage: str, skipped: Mapping[str, str]) -> str:
    why = skipped.get(stage) or f"stage {stage} has not been run"
    return f"<p class='missing'>{html.escape(what)} not available: {html.escape(why)}.</p>"


def _table(csv: Path, view: Any, note: str, skipped: Mapping[str, str]) -> str:
    """A stage's table through ``view`` (beside the paper's values), with a note."""
    if not csv.exists():
        return _missing(csv.name, csv.parent.name, skipped)
    return (view(pd.read_csv(csv)).to_html(border=0, na_rep="") +
            f"<p class='meta'>{html.escape(note)}</p>")


def _with_references(reaching_dir: Path) -> Any:
    """Table I's view, with the reference rows when ``references.csv`` exists."""
    path = reaching_dir / "references.csv"
    refs = pd.read_csv(path) if path.exists() else None
    return lambda table: tables.table1_beside_paper(table, refs)


def _figures(stage_dir: Path, stage: str, pattern: str, caption: str, page_dir: Path,
             embed: bool, skipped: Mapping[str, str]) -> str:
    """The figures ``stage_dir/pattern`` side by side (two per row)."""
    paths = sorted(stage_dir.glob(pattern))
    if not paths:
        return _missing(caption, stage, skipped)
    cells = [_figure(path, caption + (f" ({path.stem.split('_')[0]})" if "*" in pattern else ""),
                     page_dir, embed) for path in paths]
    return "<div class='grid'>" + "".join(cells) + "</div>"


def _href(path: Path, page_dir: Path) -> str:
    """``path`` relative to the page (displays from disk in a checkout, keeps the page small)."""
    return Path(os.path.relpath(Path(path).resolve(), page_dir.resolve())).as_posix()


def _figure(path: Path, caption: str, page_dir: Path, embed: bool) -> str:
    """One figure, linked relative to the page or embedded as base64."""
    src = ("data:image/png;base64," + base64.b64encode(path.read_bytes()).decode() if embed
           else _href(path, page_dir))
    return (f'<figure><img src="{html.escape(src)}" alt="{html.escape(path.name)}">'
            f"<figcaption>{html.escape(caption)}. <code>{html.escape(relative(path))}</code>"
            "</figcaption></figure>")


def _claims_section(results: Path | None, page_dir: Path) -> str:
    """``<results>/claims.csv``: each claim, its verdict (colour-coded), where it holds, and
    links to its evidence (relative to the page)."""
    head = "<h2>The paper's claims, reproduced?</h2>"
    path = None if results is None else results / "claims.csv"
    if path is None or not path.exists():
        return head + ("<p class='missing'>Claims table not available: "
                       "<code>results/claims.csv</code> has not been written "
                       "(<code>dppt.reproduce.claims.write_claims</code>).</p>")
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    rows = []
    for claim in frame.itertuples(index=False):
        links = []
        for item in (e for e in claim.evidence.split("; ") if e):
            target, _, anchor = item.partition("#")
            href = _href(results.parent / target, page_dir) + (f"#{anchor}" if anchor else "")
            links.append(f'<a href="{html.escape(href)}">{html.escape(item)}</a>')
        rows.append(f"<tr><td>{html.escape(claim.claim)}</td>"
                    f"<td class='verdict {claim.verdict.replace(' ', '-')}'>"
                    f"{html.escape(claim.verdict)}</td><td>{html.escape(claim.regime)}</td>"
                    f"<td>{'<br>'.join(links)}</td></tr>")
    return (head + "<table class='claims'><thead><tr><th>claim</th><th>verdict</th>"
            "<th>regime</th><th>evidence</th></tr></thead><tbody>" + "".join(rows) +
            "</tbody></table><p class='meta'>Each verdict is a rule on the measured numbers "
            "(docs/design.md §8, <code>dppt/reproduce/claims.py</code>): "
            f"<code>{html.escape(relative(path))}</code>.</p>")


def _verification_section(path: Path, dirs: Mapping[str, Path]) -> str:
    """``verification.json`` (``dppt verify``), when there is one: agreed / total per output,
    and a warning when a stage finished after it was written (it then shows an earlier run)."""
    record = read_json(path)
    if not record or not isinstance(record.get("outputs"), dict):
        return ""
    rows = [{"output": name, "agreed": out.get("agreed"), "total": out.get("total"),
             "note": out.get("skipped", "" if out.get("passes") else "below the threshold")}
            for name, out in record["outputs"].items()]
    finished = {s: (read_json(Path(d) / "provenance.json") or {}).get("finished")
                for s, d in dirs.items()}
    stale = [s for s, info in record.get("reproduction", {}).get("stages", {}).items()
             if finished.get(s) not in (None, info.get("finished"))]
    changed = ", ".join(c.get("claim", "") for c in record.get("verdicts_changed", []))
    return ("<h2>Verification against the reference</h2>" +
            pd.DataFrame(rows).to_html(index=False, border=0) +
            f"<p class='meta'><b>{'agrees' if record.get('agrees') else 'disagrees'}</b> "
            f"with {html.escape(str(record.get('reference', {}).get('source')))}; machine and "
            f"precision (as recorded): {'same' if record.get('same_machine') else 'different'}"
            "; verdicts changed: "
            f"{html.escape(changed or 'none')} (<code>dppt verify</code>, docs/design.md §9, "
            f"<code>{html.escape(relative(path))}</code>).</p>" +
            (f"<p class='missing'>Written before {html.escape(', '.join(stale))} finished: it "
             "verifies an earlier run; run <code>dppt verify</code> again.</p>" if stale else ""))


def _inline(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", text)


def markdown_html(text: str) -> str:
    """Minimal Markdown as HTML: ``#`` headings, paragraphs, ``- `` bullets, `code`, **bold**."""
    out: list[str] = []
    kind, lines = "", []  # the block being read: "p" (paragraph) or "ul" (bullets)

    def flush(kind: str, lines: list[str]) -> None:
        if kind == "p":
            out.append("<p>" + _inline(" ".join(lines)) + "</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in lines) + "</ul>")

    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            flush(kind, lines)
            kind, lines = "", []
            if stripped:
                out.append(f"<h3>{_inline(stripped.lstrip('#').strip())}</h3>")
        elif stripped.startswith(("- ", "* ")):
            if kind != "ul":
                flush(kind, lines)
                kind, lines = "ul", []
            lines.append(stripped[2:])
        elif kind == "ul" and line[:1].isspace():  # a bullet's continuation line
            lines[-1] += " " + stripped
        else:
            if kind != "p":
                flush(kind, lines)
                kind, lines = "p", []
            lines.append(stripped)
    flush(kind, lines)
    return "".join(out)


REGIME_FIGURES = (("robot_heatmap.png", "Robot tasks: mean reward per object placement, "
                   "budget and TRPO step size"),
                  ("reaching_heatmap.png", "Reaching (Table I's TRPO): novel-target reward per "
                   "number of training targets and step size"))


def _regimes_section(regimes_dir: Path | None, page_dir: Path, embed: bool,
                     skipped: Mapping[str, str]) -> str:
    """The regime map: its heatmaps, its reading (``reading.md``) and a link to its report."""
    head = "<h2>In which regime does the paper's claim hold?</h2>"
    figures = [(regimes_dir / name, caption) for name, caption in REGIME_FIGURES
               if regimes_dir is not None and (regimes_dir / name).exists()]
    reading = None if regimes_dir is None else regimes_dir / "reading.md"
    report = ('<p>The full map: <a href="regimes.html">regimes.html</a>.</p>'
              if (page_dir / "regimes.html").exists() else "")
    if not figures and (reading is None or not reading.exists()):
        return head + _missing("The regime map", "regimes", skipped) + report
    parts = [head]
    if reading is not None and reading.exists():
        parts.append(markdown_html(reading.read_text(encoding="utf-8")))
    if figures:
        parts.append("<div class='grid'>" + "".join(
            _figure(path, caption, page_dir, embed) for path, caption in figures) + "</div>")
    return "".join(parts) + report


def _reading(path: Path) -> str:
    """A stage's generated ``reading.md`` (without its title), or nothing."""
    if not path.exists():
        return ""
    text = path.read_text(encoding="utf-8")
    return markdown_html("\n".join(line for line in text.splitlines() if not line.startswith("# ")))


def _seconds(value: Any) -> str:
    if not isinstance(value, int | float):
        return ""
    return f"{value / 60:.1f} min" if value >= 120 else f"{value:.0f} s"


def write_index(stage_dirs: Mapping[str, Path] | Path, reports_dir: Path,
                run: Mapping[str, Any] | None = None, embed_images: bool = False,
                runs: Path | None = None, results: Path | None = None) -> Path:
    """Write ``reports_dir/index.html`` from the stage outputs in ``stage_dirs``.

    ``stage_dirs`` maps a stage to its output folder (a single folder means
    ``<folder>/<stage>`` for every stage). ``runs`` (default ``<workspace>/runs``) is listed at the
    end: every ablation run on this machine, with the knobs it changed. A stage missing from
    ``stage_dirs`` is read from ``<workspace>/results/<stage>`` (:func:`dppt.io.workspace_root`).
    ``results`` is the folder holding ``claims.csv`` and ``regimes/`` (default: the folder
    holding the stage folders when they share one; none for ablations under ``runs/``).

    The page opens with the claims table (``<results>/claims.csv``, verdicts colour-coded,
    evidence linked relative to the page), ``dppt verify``'s agreed / total per output when
    ``<results>/verification.json`` (else ``reports_dir/verification.json``) exists, the
    regime map (``regimes/*_heatmap.png``, ``regimes/reading.md``, a link to ``regimes.html``);
    then both tables beside the paper's values, every figure, links to the stage reports and
    provenance. Figures are linked relative to the page (``../results/...``: they display when
    the page is opened from disk in a checkout and keep the page small in git), or embedded as
    base64 with ``embed_images`` for a page that stands alone. ``run`` is ``reproduce``'s record.
    """
    run = dict(run or {})
    skipped = run.get("skipped", {})
    if isinstance(stage_dirs, str | Path):
        stage_dirs = {name: Path(stage_dirs) / name for name in STAGES}
    dirs = {name: Path(stage_dirs.get(name, workspace_root() / "results" / name))
            for name in STAGES}
    results = Path(results) if results is not None else results_root(dirs)
    regimes_dir = dirs.get("regimes") or (results / "regimes" if results else None)

    def figures(stage: str, pattern: str, caption: str) -> str:
        return _figures(dirs[stage], stage, pattern, caption, reports_dir, embed_images,
                        skipped)

    parts = ["<h1>Deep Predictive Policy Training, reproduced</h1>",
             "<p class='meta'>Ghadirzadeh, Maki, Kragic and Björkman, <i>Deep Predictive Policy "
             "Training using Reinforcement Learning</i>, IROS 2017, reproduced in MuJoCo on a CPU "
             "by <code>dppt</code>.</p>"]
    if run:
        machine = run.get("machine", {})
        parts.append(
            f"<p class='meta'>profile <b>{html.escape(str(run.get('profile')))}</b> · commit "
            f"<code>{html.escape(str(run.get('git_commit')))}</code> · finished "
            f"{html.escape(str(run.get('finished')))} · took "
            f"<b>{_seconds(run.get('duration_seconds'))}</b> on "
            f"{html.escape(str(machine.get('platform')))} "
            f"({machine.get('cpus')} CPUs) · <code>{html.escape(str(run.get('command')))}</code>"
            "</p>")
    links = [f'<a href="{s.notebook}.html">{html.escape(s.title)}</a>' for s in STAGES.values()
             if (reports_dir / f"{s.notebook}.html").exists()]
    parts.append("<nav>Reports: " + (" ".join(links) or "none yet") + "</nav>")
    parts += [
        _claims_section(results, reports_dir),
        _verification_section((results or reports_dir) / "verification.json", dirs),
        _regimes_section(regimes_dir, reports_dir, embed_images, skipped),
        "<h2>Table I: simulated reaching, deterministic policies</h2>",
        _table(dirs["reaching"] / "table1.csv", _with_references(dirs["reaching"]),
               "Mean reward over targets of the mean action after training, mean over trials "
               "[t 95 % interval over trials], beside the paper's value; each policy scored with "
               "the reward it was trained with. References (not policies): the untrained policy "
               "(mean action 0) and the best of many prior samples through g_b (the decoder's "
               "ceiling).", skipped),
        "<h2>Table II: robot tasks, deterministic policies</h2>",
        _table(dirs["robot_tasks"] / "table2.csv", tables.table2_beside_paper,
               "Mean reward over attempts (and seeds) with no, known and unknown distractors "
               "[t 95 % interval over seeds], or ± std over the attempts of one seed.",
               skipped),
        "<h3>Which layer limits Table II?</h3>",
        _table(dirs["robot_tasks"] / "diagnosis.csv", tables.diagnosis_summary,
               "Measured without perception: the behaviour ceiling (the best decoded prior "
               "sample per scene: what a perfect policy over g_b could get) and TRPO on the true "
               "object position (the paper's budget and four times it); mean over seeds "
               "[seed range]. Perception's own error is in the perception table below.",
               skipped),
        "<h3>Data efficiency: attempts to the paper's score on the whole region</h3>",
        _table(dirs["robot_tasks"] / "efficiency_summary.csv", tables.efficiency_summary,
               "Beyond the paper: faithful TRPO and the data-efficient trpo_replay and "
               "more (docs/design.md §7) over the whole task region for up to 720 attempts, the "
               "deterministic policy scored on 36 fresh scenes without distractors every 60 "
               "attempts; the first budget at which the mean over seeds reaches the paper's "
               "Table II score.", skipped),
        figures("robot_tasks", "efficiency.png", "Reward of the deterministic policy against "
                "attempts on the whole region; dashed: the paper's Table II score"),
        "<h3>Model draws: how far Table II's cells move with the layers' training draws</h3>",
        _reading(dirs["draws"] / "reading.md"),
        figures("draws", "draws.png", "Table II's headline cells (no distractors) on each "
                "training draw of f_p and g_b: t 95 % intervals over seeds (colours), and over "
                "draws and seeds (black); dashed: the paper's value"),
        "<h2>Fig. 5 and Fig. 6: learning curves</h2>",
        figures("reaching", "fig5.png", "Fig. 5: average reward of the stochastic policy per "
                "iteration, simulated reaching (faithful rllab defaults, as the paper)"),
        figures("reaching", "fig5_extended.png", "Fig. 5 with every variant (corrected "
                "algorithms, sb3-contrib peer, no behaviour layer, plus: trpo_replay, more)"),
        figures("robot_tasks", "fig6.png", "Fig. 6: reward of the stochastic policy against "
                "attempts on the robot (grasping and ball throwing; faithful TRPO, "
                "trpo_replay and more)"),
        "<h2>Fig. 7: feature points with known (top) and unknown (bottom) distractors</h2>",
        figures("perception", "*_features.png", "Fig. 7: feature points of f_p"),
        "<h2>Perception super-layer</h2>",
        _table(dirs["perception"] / "summary.csv", tables.perception_summary,
               "Linear read-out of the 16 feature points to the object's table position, on real "
               "renders of the robot world (the paper shows Fig. 7 only).", skipped),
        figures("perception", "*_dataset.png", "Training inputs and their clean targets"),
        figures("perception", "*_convergence.png", "Held-out read-out error and reconstruction "
                "against training epoch (the curves the epoch count is read from)"),
        figures("perception", "*_benchmark_failures.png", "Held-out distractor benchmark: "
                "feature points on the worst read-out failures (error above 3 cm)"),
        "<h2>Behaviour super-layer</h2>",
        _table(dirs["behavior"] / "summary.csv", tables.behavior_summary,
               "Decoded prior samples should be valid and cover the training outcomes "
               "(docs/design.md §5; the paper reports no numbers).", skipped),
        figures("behavior", "*_reconstructions.png", "Trajectory VAE: reconstructions"),
        figures("behavior", "*_traversal.png", "Trajectory VAE: latent traversals, coverage"),
        _stages_table(dirs, reports_dir, run),
        _runs_table(runs),
    ]
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<title>dppt: reproduction report</title>"
            f"<style>{CSS}</style></head><body>{''.join(parts)}</body></html>\n")
    return atomic_write(reports_dir / "index.html", lambda p: p.write_text(page, "utf-8"))


def _runs_table(runs: Path | None) -> str:
    """Every run under ``runs/`` (ablations, other profiles), newest first."""
    frame = list_runs(runs or runs_dir())
    if frame.empty:
        return ("<h2>Other runs on this machine</h2><p class='meta'>None: every ablation or "
                "non-paper profile writes to <code>runs/&lt;stage&gt;/&lt;hash&gt;/</code> "
                "(git-ignored) and is listed here; <code>dppt runs</code> lists them too.</p>")
    return ("<h2>Other runs on this machine</h2>" + frame.to_html(index=False, border=0) +
            "<p class='meta'>Ablations and other profiles (git-ignored, never the committed "
            "results); <code>changed</code>: the knobs that differ from the profile's "
            "defaults.</p>")


def _stages_table(dirs: Mapping[str, Path], reports_dir: Path, run: Mapping[str, Any]) -> str:
    rows = []
    for stage in STAGES.values():
        prov = read_json(dirs[stage.name] / "provenance.json") or {}
        sweep = prov.get("sweep", {})
        report = (f'<a href="{stage.notebook}.html">{stage.notebook}.html</a>'
                  if (reports_dir / f"{stage.notebook}.html").exists() else "")
        status = run.get("skipped", {}).get(stage.name) or ("" if prov else "not run")
        rows.append({"stage": stage.name, "report": report, "profile": prov.get("profile", ""),
                     "commit": str(prov.get("git_commit", ""))[:12],
                     "trials": sweep.get("trials", ""), "cached": sweep.get("cached", ""),
                     "compute": _seconds(sweep.get("compute_seconds")),
                     "wall": _seconds(sweep.get("wall_seconds")),
                     "finished": prov.get("finished", ""), "note": html.escape(status)})
    frame = pd.DataFrame(rows).set_index("stage")
    return ("<h2>Stages and provenance</h2>" + frame.to_html(escape=False, border=0) +
            "<p class='meta'>compute: sum of the trials' seconds (including trials finished by "
            "earlier, interrupted runs); wall: the last run that wrote the stage. Per-stage "
            "details in <code>results/&lt;stage&gt;/provenance.json</code>.</p>")
