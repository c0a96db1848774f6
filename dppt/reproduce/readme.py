"""The README's result tables, generated from the committed results (never typed by hand).

The README marks each generated table with a pair of comments::

    <!-- dppt:table2 -->
    | ... the table ... |
    <!-- /dppt:table2 -->

:func:`update_readme` rewrites every marked block from the stage outputs (``dppt reproduce``
does it after a reference run), and ``tests/test_readme.py`` checks that the committed README
equals what the committed results give, so the README and ``results/`` cannot disagree. The
tables are the same views as the notebooks' and the index's (``dppt.reproduce.tables``). The
CSVs are checked against the digests and shapes their stage's provenance lists, as
:func:`dppt.reproduce.runner.read_stage` does: an altered or cut table is an error naming it.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from pathlib import Path

import pandas as pd

from dppt.io import REPO_ROOT, atomic_write, in_checkout, workspace_root
from dppt.reproduce.claims import read_claims, results_root
from dppt.reproduce.runs import check_outputs, read_json
from dppt.reproduce.tables import (
    behavior_summary,
    diagnosis_summary,
    efficiency_summary,
    perception_summary,
    regimes_reaching_summary,
    regimes_robot_summary,
    table1_beside_paper,
    table2_beside_paper,
)


def evidence_links(evidence: str, base: str = "") -> str:
    """A claim's evidence (``; ``-separated paths) as Markdown links, relative to ``base``."""
    paths = [p for p in str(evidence).split("; ") if p]
    return ", ".join(f"[{p.removeprefix('results/')}]({base}{p})" for p in paths)


def claims_summary(claims: pd.DataFrame) -> pd.DataFrame:
    """The claims table (``results/claims.csv``): claim | verdict | regime | evidence links."""
    return pd.DataFrame({"verdict": list(claims.verdict), "regime": list(claims.regime),
                         "evidence": [evidence_links(e) for e in claims.evidence]},
                        index=pd.Index(list(claims.claim), name="claim"))


#: block name -> (stage, CSV files read, view of those frames); the claims table is
#: ``<results>/claims.csv``, beside the stage folders (computed from them if not written yet)
BLOCKS: dict[str, tuple[str, tuple[str, ...], Callable[..., pd.DataFrame]]] = {
    "claims": ("reaching", ("../claims.csv",), claims_summary),
    "table1": ("reaching", ("table1.csv", "references.csv"), table1_beside_paper),
    "table2": ("robot_tasks", ("table2.csv",), table2_beside_paper),
    "diagnosis": ("robot_tasks", ("diagnosis.csv",), diagnosis_summary),
    "efficiency": ("robot_tasks", ("efficiency_summary.csv",), efficiency_summary),
    "behavior": ("behavior", ("summary.csv",), behavior_summary),
    "perception": ("perception", ("summary.csv",), perception_summary),
    "regimes_robot": ("regimes", ("robot.csv",), regimes_robot_summary),
    "regimes_reaching": ("regimes", ("reaching.csv",), regimes_reaching_summary),
}
#: rows left out of the README (they vary from run to run; the index and reports show them)
TIMING_ROWS = ("training seconds",)
MARKER = re.compile(r"(<!-- dppt:(\w+) -->\n)(.*?)(<!-- /dppt:\2 -->)", re.S)


#: shorter column labels for the wide tables
SHORT = {"training targets": "training", "novel targets": "novel", "continuous": "cont.",
         "discrete": "disc."}


def markdown(frame: pd.DataFrame) -> str:
    """A DataFrame of strings (index and possibly two-level columns) as a Markdown table."""
    columns = [" ".join(SHORT.get(str(p), str(p)) for p in c if str(p))
               if isinstance(c, tuple) else str(c) for c in frame.columns]
    index_name = " / ".join(str(n) for n in frame.index.names if n) or ""
    rows = [[index_name, *columns], ["---"] * (len(columns) + 1)]
    for label, values in zip(frame.index, frame.itertuples(index=False), strict=True):
        label = " · ".join(str(p) for p in label if str(p)) if isinstance(label, tuple) \
            else str(label)
        rows.append([label, *("" if pd.isna(v) else str(v) for v in values)])
    return "\n".join("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |"
                     for row in rows) + "\n"


def block(name: str, stage_dirs: Mapping[str, Path]) -> str:
    """One generated block, from the CSVs of its stage."""
    stage, files, view = BLOCKS[name]
    if name == "claims":
        results = results_root(stage_dirs) or Path(stage_dirs[stage]).parent
        frame = view(read_claims(results, stage_dirs))
    else:
        folder = Path(stage_dirs[stage])
        check_outputs(folder, read_json(folder / "provenance.json") or {})  # as read_stage
        frame = view(*[pd.read_csv(folder / f) for f in files])
    frame = frame[[str(i) not in TIMING_ROWS for i in frame.index]]
    return markdown(frame)


def _default_dirs() -> dict[str, Path]:
    return {stage: workspace_root() / "results" / stage for stage, _, _ in BLOCKS.values()}


def render(text: str, stage_dirs: Mapping[str, Path] | None = None) -> str:
    """``text`` with every marked block regenerated (unknown block names are an error).

    ``stage_dirs`` overrides the checkout's ``results/<stage>`` folders; a stage it does not
    name (``dppt reproduce --only`` runs some) is read from the checkout's results."""
    dirs = {**_default_dirs(), **(stage_dirs or {})}

    def fill(match: re.Match) -> str:
        name = match.group(2)
        if name not in BLOCKS:
            raise ValueError(f"README block {name!r} is not one of {tuple(BLOCKS)}")
        return match.group(1) + block(name, dirs) + match.group(4)

    return MARKER.sub(fill, text)


def update_readme(path: Path | None = None, stage_dirs: Mapping[str, Path] | None = None
                  ) -> bool:
    """Regenerate the README's blocks in place; whether anything changed.

    ``path`` defaults to the checkout's README; an installed ``dppt`` has none (ValueError), so
    it never writes beside the installed package.
    """
    if path is None and not in_checkout():
        raise ValueError("update_readme needs path= outside a checkout of the dppt repository "
                         f"(the installed package at {REPO_ROOT / 'dppt'} has no README)")
    path = path or REPO_ROOT / "README.md"
    text = path.read_text()
    new = render(text, stage_dirs)
    if new != text:
        atomic_write(path, lambda p: p.write_text(new))
    return new != text


__all__ = ["BLOCKS", "block", "claims_summary", "evidence_links", "markdown", "render",
           "update_readme"]
