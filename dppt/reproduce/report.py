"""``reports/index.html``, the reproduction's front page, and ``dppt verify``'s record beside it
(docs/design.md §9).

:func:`write_index` renders ``templates/index.html.j2`` (jinja2, autoescaped): the claims table,
the agreement with the paper, the regime map, both tables beside the paper's values
(``DataFrame.to_html``), the figures, the readings (Markdown by mistune), the provenance and the
verification's outcome. The stage reports it links are made by :mod:`dppt.reproduce.notebooks`.
"""

from __future__ import annotations

import base64
import os
from collections.abc import Mapping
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
from dppt.io import atomic_write, workspace_root
from dppt.reproduce.runs import list_runs, runs_dir
from dppt.reproduce.stages import STAGES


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

