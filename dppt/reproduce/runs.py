"""Where a stage's outputs go, and the runs on this machine.

The paper profile with default knobs is the *reference* run: it writes the committed
``results/<stage>/``. Any other protocol writes to the git-ignored
``runs/<stage>/<protocol hash>/`` with ``config.json`` and ``provenance.json`` beside its tables
(:func:`default_out`), so an ablation never overwrites a committed result; :func:`list_runs`
lists them (``dppt runs`` and the index).

These folders are relative to the *workspace* (:func:`dppt.io.workspace_root`): the repository
in a checkout, the current working directory for an installed ``dppt``.

:func:`check_outputs` checks a stage's outputs against the digests and shapes its provenance
lists (what :func:`dppt.reproduce.outputs.read_stage` and the README writer read).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from dppt.analysis.records import read_json, relative
from dppt.io import file_digest, workspace_root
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


class OutputError(ValueError):
    """A stage output that is missing, truncated or altered (its digest, rows or columns differ
    from what its provenance lists); the message names the file."""


def check_outputs(out: Path, provenance: Mapping[str, Any]) -> None:
    """Check every file the provenance's ``outputs`` lists: present, its SHA-256 as recorded
    and, for a table, its rows and columns. Raises :class:`OutputError` naming the first bad
    file. Outputs written before digests were recorded (no ``outputs``) are not checked."""
    out = Path(out)
    for name, entry in (provenance.get("outputs") or {}).items():
        path = out / name
        if not path.is_file():
            raise OutputError(f"{path} is missing (listed in {out / 'provenance.json'})")
        if "sha256" in entry and file_digest(path) != entry["sha256"]:
            raise OutputError(f"{path} was altered or is incomplete: its sha256 differs from "
                              f"the one {out / 'provenance.json'} records")
        if "rows" in entry:
            try:
                table = pd.read_csv(path)
            except (ValueError, pd.errors.ParserError) as err:
                raise OutputError(f"{path} cannot be read as a table: {err}") from err
            shape = (len(table), [str(c) for c in table.columns])
            if shape != (entry["rows"], entry.get("columns")):
                raise OutputError(f"{path} has {shape[0]} rows and columns {shape[1]}, "
                                  f"expected {entry['rows']} rows and {entry.get('columns')}")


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


__all__ = ["OutputError", "check_outputs", "default_out", "list_runs",
           "runs_dir"]
