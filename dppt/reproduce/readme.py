"""The result tables of the README and the documentation pages, generated from the committed
results (never typed by hand).

The README and the pages of ``docs/`` mark each generated table with a pair of comments::

    <!-- dppt:table2 -->
    | ... the table ... |
    <!-- /dppt:table2 -->

:func:`update_readme` rewrites every marked block of every page (:func:`pages`) from the stage
outputs (``dppt reproduce`` does it after a reference run), and ``tests/test_readme.py`` checks
that the committed pages equal what the committed results give, so the README, the docs and
``results/`` cannot disagree. Links in a block are relative to the page that holds it
(:func:`link_base`). The tables are the same views as the notebooks' and the index's
(``dppt.analysis.tables``; the model-draw study's is :func:`draws_summary`). The
CSVs are checked against the digests and shapes their stage's provenance lists, as
:func:`dppt.reproduce.outputs.read_stage` does: an altered or cut table is an error naming it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from pathlib import Path

import pandas as pd

from dppt.analysis.agreement import folder_side, paper_agreement, summary_table
from dppt.analysis.claims import read_claims, results_root
from dppt.analysis.records import read_json
from dppt.analysis.tables import (
    CONDITIONS,
    TASK_NAMES,
    behavior_summary,
    diagnosis_summary,
    efficiency_summary,
    markdown,
    perception_summary,
    regimes_reaching_summary,
    regimes_robot_summary,
    table1_beside_paper,
    table2_beside_paper,
)
from dppt.analysis.unstated import unstated_table
from dppt.io import REPO_ROOT, atomic_write, in_checkout, workspace_root
from dppt.reproduce.runs import check_outputs


def evidence_links(evidence: str, base: str = "") -> str:
    """A claim's evidence (``; ``-separated paths) as Markdown links, relative to ``base``."""
    paths = [p for p in str(evidence).split("; ") if p]
    return ", ".join(f"[{p.removeprefix('results/')}]({base}{p})" for p in paths)


def claims_summary(claims: pd.DataFrame, base: str = "") -> pd.DataFrame:
    """The claims table (``results/claims.csv``): claim | verdict | regime | evidence links
    (relative to ``base``, the page's way to the repository root)."""
    return pd.DataFrame({"verdict": list(claims.verdict), "regime": list(claims.regime),
                         "evidence": [evidence_links(e, base) for e in claims.evidence]},
                        index=pd.Index(list(claims.claim), name="claim"))


#: the draws' regime labels (``results/draws/spread.csv``)
DRAW_REGIMES = {"whole_region": "whole region", "paper": "paper regime"}


def draws_summary(spread: pd.DataFrame) -> pd.DataFrame:
    """The model-draw study (``results/draws/spread.csv``): per task, regime and policy search
    (rows) and distractor condition (columns), the mean over draws and seeds with its 95 %
    interval; ``†`` where the F test detects a draw effect (p < 0.05)."""
    def cell(row: pd.Series) -> str:
        if any(math.isnan(v) for v in (row.ci_low, row.ci_high)):
            return f"{row.mean_reward:.2f}"
        mark = " †" if str(row.draw_detected) == "True" else ""
        return f"{row.mean_reward:.2f} [{row.ci_low:.2f}, {row.ci_high:.2f}]{mark}"

    table = spread.set_index(["task", "regime", "policy_search", "distractors"])
    conditions = [c for c in CONDITIONS if c in set(spread.distractors)]
    rows, index = [], []
    for regime in (r for r in DRAW_REGIMES if r in set(spread.regime)):
        for search in dict.fromkeys(spread.policy_search):
            for task in (t for t in TASK_NAMES if t in set(spread.task)):
                rows.append([cell(table.loc[(task, regime, search, c)])
                             if (task, regime, search, c) in table.index else ""
                             for c in conditions])
                index.append((TASK_NAMES[task], DRAW_REGIMES[regime], search))
    return pd.DataFrame(rows, columns=conditions, index=pd.MultiIndex.from_tuples(
        index, names=["task", "regime", "policy search"]))


#: block name -> (stage, CSV files read, view of those frames); the claims table is
#: ``<results>/claims.csv``, beside the stage folders (computed from them if not written yet),
#: the paper agreement is computed from them (``dppt.analysis.agreement``), and the unstated
#: choices read no results (``dppt.analysis.unstated``: the registry, with today's knobs)
BLOCKS: dict[str, tuple[str, tuple[str, ...], Callable[..., pd.DataFrame]]] = {
    "claims": ("reaching", ("../claims.csv",), claims_summary),
    "agreement": ("reaching", ("../paper_agreement.csv",), summary_table),
    "table1": ("reaching", ("table1.csv", "references.csv"), table1_beside_paper),
    "table2": ("robot_tasks", ("table2.csv",), table2_beside_paper),
    "diagnosis": ("robot_tasks", ("diagnosis.csv",), diagnosis_summary),
    "efficiency": ("robot_tasks", ("efficiency_summary.csv",), efficiency_summary),
    "behavior": ("behavior", ("summary.csv",), behavior_summary),
    "perception": ("perception", ("summary.csv",), perception_summary),
    "regimes_robot": ("regimes", ("robot.csv",), regimes_robot_summary),
    "regimes_reaching": ("regimes", ("reaching.csv",), regimes_reaching_summary),
    "draws": ("draws", ("spread.csv",), draws_summary),
    "unstated": ("reaching", (), unstated_table),
}
#: rows left out of the README (they vary from run to run; the index and reports show them)
TIMING_ROWS = ("training seconds",)
MARKER = re.compile(r"(<!-- dppt:(\w+) -->\n)(.*?)(<!-- /dppt:\2 -->)", re.S)


#: shorter column labels for the wide tables
def block(name: str, stage_dirs: Mapping[str, Path], base: str = "") -> str:
    """One generated block, from the CSVs of its stage (links relative to ``base``)."""
    stage, files, view = BLOCKS[name]
    if name == "claims":
        results = results_root(stage_dirs) or Path(stage_dirs[stage]).parent
        frame = view(read_claims(results, stage_dirs), base)
    elif name == "agreement":
        results = results_root(stage_dirs) or Path(stage_dirs[stage]).parent
        frame = view(paper_agreement(folder_side(results, stage_dirs)))
    elif name == "unstated":
        frame = view()
    else:
        folder = Path(stage_dirs[stage])
        check_outputs(folder, read_json(folder / "provenance.json") or {})  # as read_stage
        frame = view(*[pd.read_csv(folder / f) for f in files])
    frame = frame[[str(i) not in TIMING_ROWS for i in frame.index]]
    return markdown(frame)


def _default_dirs() -> dict[str, Path]:
    return {stage: workspace_root() / "results" / stage for stage, _, _ in BLOCKS.values()}


def render(text: str, stage_dirs: Mapping[str, Path] | None = None, base: str = "") -> str:
    """``text`` with every marked block regenerated (unknown block names are an error), its
    links relative to ``base`` (``""`` for the README, ``"../"`` for a page of ``docs/``).

    ``stage_dirs`` overrides the checkout's ``results/<stage>`` folders; a stage it does not
    name (``dppt reproduce --only`` runs some) is read from the checkout's results."""
    dirs = {**_default_dirs(), **(stage_dirs or {})}

    def fill(match: re.Match) -> str:
        name = match.group(2)
        if name not in BLOCKS:
            raise ValueError(f"README block {name!r} is not one of {tuple(BLOCKS)}")
        return match.group(1) + block(name, dirs, base) + match.group(4)

    return MARKER.sub(fill, text)


def pages(root: Path = REPO_ROOT) -> list[Path]:
    """The pages whose marked blocks are generated: the README and the pages of ``docs/``."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def link_base(page: Path, root: Path = REPO_ROOT) -> str:
    """How links on ``page`` reach the repository root: ``""`` for the README, ``"../"`` for a
    page of ``docs/`` (``""`` for a page outside the repository)."""
    try:
        depth = len(page.resolve().parent.relative_to(root.resolve()).parts)
    except ValueError:
        return ""
    return "../" * depth


def update_readme(path: Path | None = None, stage_dirs: Mapping[str, Path] | None = None
                  ) -> bool:
    """Regenerate the marked blocks in place; whether anything changed.

    ``path`` is one page; by default every page of the checkout (:func:`pages`: the README and
    ``docs/*.md``). An installed ``dppt`` has no README (ValueError), so it never writes beside
    the installed package.
    """
    if path is None and not in_checkout():
        raise ValueError("update_readme needs path= outside a checkout of the dppt repository "
                         f"(the installed package at {REPO_ROOT / 'dppt'} has no README)")
    changed = False
    for page in [path] if path is not None else pages():
        text = page.read_text()
        new = render(text, stage_dirs, link_base(page))
        if new != text:
            atomic_write(page, lambda p, new=new: p.write_text(new))
            changed = True
    return changed


__all__ = ["BLOCKS", "block", "claims_summary", "draws_summary", "evidence_links", "link_base",
           "pages", "render", "update_readme"]
