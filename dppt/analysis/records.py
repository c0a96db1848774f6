"""The JSON records and paths that stage outputs carry (``provenance.json``, ``config.json``,
``verification.json``), read the same way by every reader of results."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from dppt.io import workspace_root


def read_json(path: Path) -> dict[str, Any] | None:
    """The JSON object at ``path``, or None when it is missing or unreadable."""
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def relative(path: Path) -> str:
    """A path as records show it: relative to the workspace when inside it, else absolute."""
    path, root = Path(path).resolve(), workspace_root().resolve()
    return str(path.relative_to(root)) if path.is_relative_to(root) else str(path)
