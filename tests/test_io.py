"""``git_commit``: what a reproduction rewrites itself does not make its commit dirty."""

from __future__ import annotations

import subprocess

import pytest

from dppt import io


def git(root, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


@pytest.mark.parametrize("edited, dirty", [
    ("README.md", False), ("results/table.csv", False), ("reports/index.html", False),
    ("docs/design.md", False), ("docs/sub/page.md", True), ("docs/img/figure.txt", True),
    ("dppt/module.py", True)])
def test_dirty_ignores_what_a_reproduction_rewrites(tmp_path, monkeypatch, edited, dirty):
    files = ["README.md", "results/table.csv", "reports/index.html", "docs/design.md",
             "docs/sub/page.md", "docs/img/figure.txt", "dppt/module.py"]
    for name in files:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("committed\n")
    git(tmp_path, "init", "-q")
    git(tmp_path, "add", ".")
    git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "c")
    monkeypatch.setattr(io, "REPO_ROOT", tmp_path)
    monkeypatch.setattr(io, "in_checkout", lambda: True)
    clean = io.git_commit()
    assert len(clean) == 40 and "+" not in clean
    (tmp_path / edited).write_text("rewritten\n")
    assert io.git_commit() == clean + ("+dirty" if dirty else "")
