"""The repository stands on its own: the README's and the docs pages' tables from the committed
results, design docs, no reference to documents outside the repository."""

from __future__ import annotations

import re
import subprocess

import pytest

from dppt.io import REPO_ROOT
from dppt.reproduce.readme import BLOCKS, MARKER, link_base, pages, render

#: what no file may mention: the team's brief outside the repository, its issue numbers
FORBIDDEN = re.compile(r"\.\./shared|\bSPEC\b|\b[Ii]ssues? #?\d+|\bissue item\b")


#: the generated tables the README shows; the docs pages show every table
README_BLOCKS = ("agreement", "claims", "draws", "table1", "table2")


def test_readme_tables_are_the_committed_results():
    text = (REPO_ROOT / "README.md").read_text()
    names = [m.group(2) for m in MARKER.finditer(text)]
    assert sorted(names) == sorted(README_BLOCKS), "the README's tables, each once"
    assert render(text) == text, "README tables differ from results/: run dppt reproduce"


@pytest.mark.parametrize("page", [p.name for p in pages()[1:]])
def test_docs_tables_are_the_committed_results(page):
    path = REPO_ROOT / "docs" / page
    text = path.read_text()
    names = [m.group(2) for m in MARKER.finditer(text)]
    assert len(names) == len(set(names)), f"{page}: a table appears twice"
    assert render(text, base=link_base(path)) == text, \
        f"docs/{page}: its tables differ from results/: run dppt reproduce"


#: the README is the front page, not the manual: the docs hold the rest
README_MAX_LINES = 250


def test_readme_is_short():
    lines = len((REPO_ROOT / "README.md").read_text().splitlines())
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES})"


def test_every_table_is_on_a_docs_page():
    shown = {m.group(2) for page in pages()[1:] for m in MARKER.finditer(page.read_text())}
    assert shown == set(BLOCKS), f"not on any docs page: {sorted(set(BLOCKS) - shown)}"


def test_links_in_a_block_are_relative_to_its_page():
    assert link_base(REPO_ROOT / "README.md") == ""
    assert link_base(REPO_ROOT / "docs" / "index.md") == "../"
    text = "<!-- dppt:claims -->\n<!-- /dppt:claims -->"
    assert "](results/reaching/" in render(text)
    docs = render(text, base="../")
    assert "](../results/reaching/" in docs and "](results/" not in docs


def test_update_readme_rewrites_the_docs_pages_too(tmp_path, monkeypatch):
    import dppt.reproduce.readme as readme

    (tmp_path / "docs").mkdir()
    stale = "<!-- dppt:table1 -->\nstale\n<!-- /dppt:table1 -->\n"
    for name in ("README.md", "docs/reaching.md"):
        (tmp_path / name).write_text(stale)
    checkout_pages = readme.pages
    monkeypatch.setattr(readme, "pages", lambda: checkout_pages(tmp_path))
    assert readme.update_readme() is True
    for name in ("README.md", "docs/reaching.md"):
        text = (tmp_path / name).read_text()
        assert "stale" not in text and "| TRPO |" in text, name
    assert readme.update_readme() is False


def rewrite(path, text: str) -> None:
    """Write a new result into a stage folder as a stage would: with its digest and shape in
    the provenance (when it lists them), so the README check reads it."""
    import json

    import pandas as pd

    from dppt.io import file_digest

    path.write_text(text)
    provenance_path = path.parent / "provenance.json"
    provenance = json.loads(provenance_path.read_text())
    if path.name in provenance.get("outputs", {}):
        table = pd.read_csv(path)
        provenance["outputs"][path.name].update(sha256=file_digest(path), rows=len(table),
                                                columns=list(table.columns))
        provenance_path.write_text(json.dumps(provenance, indent=2) + "\n")


def test_a_changed_result_makes_the_readme_stale(tmp_path):
    import shutil

    results = {stage: tmp_path / stage for stage, _, _ in BLOCKS.values()}
    for stage, folder in results.items():
        shutil.copytree(REPO_ROOT / "results" / stage, folder)
    table = (results["robot_tasks"] / "table2.csv").read_text().replace("0.4", "0.9", 1)
    rewrite(results["robot_tasks"] / "table2.csv", table)
    text = (REPO_ROOT / "README.md").read_text()
    assert render(text, results) != text


def test_a_partial_run_reads_the_other_stages_from_the_checkout(tmp_path):
    """``dppt reproduce --only perception`` names one stage's folder; the other blocks come from
    the committed results, and only the named stage's block can change."""
    import shutil

    folder = tmp_path / "perception"
    shutil.copytree(REPO_ROOT / "results" / "perception", folder)
    text = (REPO_ROOT / "docs" / "perception.md").read_text()
    assert render(text, {"perception": folder}, "../") == render(text, base="../") == text
    summary = folder / "summary.csv"
    rewrite(summary, summary.read_text().replace("paper", "papers", 1))
    changed = render(text, {"perception": folder}, "../")
    assert changed != text and "papers" in changed
    assert changed.count("papers") == 1


def tracked_files() -> list[str]:
    done = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                          cwd=REPO_ROOT, capture_output=True, text=True)
    if done.returncode:
        pytest.skip("not a git checkout")
    return [f for f in done.stdout.splitlines() if (REPO_ROOT / f).is_file()]


def test_no_file_refers_to_documents_outside_the_repository():
    offenders = []
    for name in tracked_files():
        if name.endswith((".png", ".pt", ".npz", ".html")) or name == "tests/test_readme.py":
            continue
        try:
            text = (REPO_ROOT / name).read_text()
        except UnicodeDecodeError:
            continue
        offenders += [f"{name}:{i + 1}: {line.strip()}" for i, line in
                      enumerate(text.splitlines()) if FORBIDDEN.search(line)]
    assert not offenders, "\n".join(offenders[:30])


def test_design_decisions_are_documented():
    design = (REPO_ROOT / "docs" / "design.md").read_text()
    sections = re.findall(r"^## §(\d+)\.", design, re.M)
    assert len(sections) >= 8
    cited = {int(n) for n in re.findall(r"design\.md §(\d+)", "\n".join(
        (REPO_ROOT / f).read_text() for f in tracked_files() if f.endswith((".py", ".md"))))}
    assert cited <= {int(n) for n in sections}, "every section the code cites exists"
    for topic in ("TRPO", "REPS", "CEM", "VPG", "spatial", "VAE", "Table I", "Table II"):
        assert topic in design, topic
