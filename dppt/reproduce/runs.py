"""Where a stage's outputs go, and the runs on this machine.

The paper profile with default knobs is the *reference* run: it writes the committed
``results/<stage>/``. Any other protocol writes to the git-ignored
``runs/<stage>/<protocol hash>/`` with ``config.json`` and ``provenance.json`` beside its tables
(:func:`default_out`), so an ablation never overwrites a committed result; :func:`list_runs`
lists them (``dppt runs`` and the index).

These folders are relative to the *workspace* (:func:`dppt.io.workspace_root`): the repository
in a checkout, the current working directory for an installed ``dppt``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from dppt.io import workspace_root
from dppt.protocols import is_reference, protocol_hash


def runs_dir() -> Path:
    """Where non-reference runs are written: ``<workspace>/runs`` (git-ignored in a checkout)."""
    return workspace_root() / "runs"


def default_out(stage: str, protocol: Any) -> Path:
    """``<workspace>/results/<stage>`` for the reference protocol, else
    ``<workspace>/runs/<stage>/<hash>`` (:func:`dppt.io.workspace_root`)."""
    if is_reference(protocol):
        return workspace_root() / "results" / stage
    return runs_dir() / stage / protocol_hash(protocol)


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def relative(path: Path) -> str:
    """A path as records show it: relative to the workspace when inside it, else absolute."""
    path, root = Path(path).resolve(), workspace_root().resolve()
    return str(path.relative_to(root)) if path.is_relative_to(root) else str(path)


def list_runs(root: Path | None = None) -> pd.DataFrame:
    """Every run under ``runs/`` (stage outputs and reproductions' reports), newest first."""
    root = root or runs_dir()
    rows = []
    for provenance in sorted(root.glob("*/*/provenance.json")):
        record = read_json(provenance) or {}
        config = read_json(provenance.parent / "config.json") or {}
        rows.append({"stage": provenance.parent.parent.name,
                     "run": provenance.parent.name,
                     "profile": record.get("profile", ""),
                     "changed": json.dumps(config.get("changed", {})) if config else "",
                     "finished": record.get("finished", ""),
                     "commit": str(record.get("git_commit", ""))[:12],
                     "path": relative(provenance.parent)})
    frame = pd.DataFrame(rows, columns=["stage", "run", "profile", "changed", "finished",
                                        "commit", "path"])
    return frame.sort_values("finished", ascending=False, kind="stable").reset_index(drop=True)


__all__ = ["default_out", "list_runs", "read_json", "relative", "runs_dir"]
