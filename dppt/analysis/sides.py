"""The two sides of ``dppt verify`` (docs/design.md §9, *Verification*): a :class:`Side` is a
reproduction's or a reference's stage folders, or ``results/`` at a git revision read with ``git
show`` (:func:`locate`, :func:`committed`, :func:`reference_side`); each file's SHA-256 is checked
against its stage's provenance as it is read. The rest reads what both sides' provenance says:
their machines (:data:`MACHINE_FIELDS`), protocols and compute classes (:func:`new_draw`).
"""

from __future__ import annotations

import io
import json
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from dppt.analysis.spread import compute_class_of
from dppt.io import REPO_ROOT, bytes_digest, in_checkout, workspace_root
from dppt.protocols import PROTOCOLS

#: the stages, one per protocol, in dependency order (``dppt.reproduce.stages.STAGES``'s)
STAGE_NAMES = tuple(PROTOCOLS)
VERIFICATION = "verification.json"

#: provenance fields that name the machine and the precision a stage ran on
MACHINE_FIELDS = (("machine", "cpu_model"), ("machine", "cpu_capability"),
                  ("machine", "bf16_native"), ("hardware", "device"),
                  ("hardware", "precision"))


@dataclass
class Side:
    """One side of a comparison: a folder per stage, or ``results/`` at a git revision.

    ``stage_dirs`` maps a stage to its folder (folder sides); ``rev`` is the commit read with
    ``git show <rev>:results/<stage>/<name>`` (git sides); ``results`` holds ``claims.csv`` (None:
    none, e.g. ablations under ``runs/``); ``home`` is where ``verification.json`` goes by
    default; ``reports`` the reports folder whose index shows it. ``altered`` collects the files
    whose SHA-256 differs from their stage's provenance.
    """

    label: str
    stage_dirs: dict[str, Path] = field(default_factory=dict)
    results: Path | None = None
    rev: str | None = None
    home: Path | None = None
    reports: Path | None = None
    altered: list[str] = field(default_factory=list)
    _bytes: dict[tuple[str | None, str], bytes | None] = field(default_factory=dict,
                                                               repr=False)

    def read(self, stage: str | None, name: str) -> bytes | None:
        """The bytes of ``<stage>/<name>`` (``stage`` None: ``<results>/<name>``), or None."""
        if (stage, name) not in self._bytes:
            self._bytes[stage, name] = self._read(stage, name)
        return self._bytes[stage, name]

    def _read(self, stage: str | None, name: str) -> bytes | None:
        if self.rev is not None:
            spec = f"{self.rev}:results/{stage + '/' if stage else ''}{name}"
            done = subprocess.run(["git", "show", spec], cwd=REPO_ROOT, capture_output=True)
            return done.stdout if done.returncode == 0 else None
        folder = self.stage_dirs.get(stage) if stage else self.results
        path = None if folder is None else Path(folder) / name
        return path.read_bytes() if path is not None and path.is_file() else None

    def provenance(self, stage: str) -> dict[str, Any] | None:
        """The stage's ``provenance.json`` (None: the stage is not on this side)."""
        return _json(self.read(stage, "provenance.json"))

    def stages(self) -> list[str]:
        return [s for s in STAGE_NAMES if self.provenance(s) is not None]

    def table(self, stage: str, name: str) -> pd.DataFrame | None:
        """A CSV table, its digest checked against the stage's provenance (see ``altered``)."""
        data = self.read(stage, name)
        if data is None:
            return None
        listed = ((self.provenance(stage) or {}).get("outputs") or {}).get(name, {})
        if "sha256" in listed and bytes_digest(data) != listed["sha256"]:
            self.altered.append(f"{self.label}: {stage}/{name} differs from the sha256 its "
                                "provenance.json records")
        try:
            return pd.read_csv(io.BytesIO(data))
        except (ValueError, pd.errors.ParserError) as err:  # empty or not a table
            self.altered.append(f"{self.label}: {stage}/{name} cannot be read as a table: {err}")
            return None


def _json(data: bytes | None) -> dict[str, Any] | None:
    try:
        value = json.loads(data) if data is not None else None
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    return value if isinstance(value, dict) else None


def _label(path: Path) -> str:
    from dppt.analysis.records import relative

    return relative(path) + "/"


def _resolve_out(out: str, near: Path) -> Path:
    """A stage folder a reproduction record names: relative to the workspace that wrote it,
    which holds the record's folder ``near`` (else this one's)."""
    if Path(out).is_absolute():
        return Path(out)
    for base in (*near.resolve().parents, workspace_root()):
        if (base / out / "provenance.json").is_file():
            return base / out
    return workspace_root() / out


def _reports_of(results: Path) -> Path | None:
    """The reports folder whose index was built from the results folder ``results``."""
    reports = results.parent / "reports"
    record = _json((reports / "provenance.json").read_bytes()) if (
        reports / "provenance.json").is_file() else None
    outs = {n: s["out"] for n, s in ((record or {}).get("stages") or {}).items()
            if isinstance(s, dict) and "out" in s}
    if not outs or not (reports / "index.html").is_file():
        return None
    same = all(_resolve_out(out, reports).resolve() == (results / n).resolve()
               for n, out in outs.items())
    return reports if same else None


def locate(path: str | Path | None = None) -> Side:
    """The reproduction in ``path`` (default: the workspace's ``results/``) as a :class:`Side`.

    ``path`` may be a results folder (``<stage>/provenance.json`` inside), a folder holding
    ``results/`` (a clone, a ``dppt reproduce --out`` folder), a reproduction's reports folder
    (its ``provenance.json`` record names each stage's folder) or one stage's folder. A
    ValueError when it holds none of these.
    """
    from dppt.analysis.claims import results_root

    root = Path(path) if path is not None else workspace_root() / "results"
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder")
    record = _json((root / "provenance.json").read_bytes()) if (
        root / "provenance.json").is_file() else None
    if record and isinstance(record.get("stages"), dict):  # a reproduction's reports folder
        dirs = {n: _resolve_out(s["out"], root) for n, s in record["stages"].items()
                if isinstance(s, dict) and "out" in s}
        results = results_root(dirs)
        return Side(_label(root), dirs, results, home=results or root, reports=root)
    if record and record.get("stage") in STAGE_NAMES:  # one stage's folder
        return Side(_label(root), {record["stage"]: root}, None, home=root)
    if not _stage_folders(root) and _stage_folders(root / "results"):
        root = root / "results"
    dirs = _stage_folders(root)
    if not dirs:
        raise ValueError(f"no results in {root}: no <stage>/provenance.json (stages "
                         f"{', '.join(STAGE_NAMES)}) and no reproduction record")
    return Side(_label(root), dirs, root, home=root, reports=_reports_of(root))


def _stage_folders(root: Path) -> dict[str, Path]:
    return {s: root / s for s in STAGE_NAMES if (root / s / "provenance.json").is_file()}


def committed(rev: str = "HEAD") -> Side | None:
    """``results/`` as committed at git revision ``rev`` of this checkout (None: not a checkout,
    no git, or no ``results/`` at ``rev``)."""
    if not in_checkout():
        return None
    try:
        done = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                              cwd=REPO_ROOT, capture_output=True, text=True)
        sha = done.stdout.strip()
        if done.returncode or subprocess.run(["git", "cat-file", "-e", f"{sha}:results"],
                                             cwd=REPO_ROOT, capture_output=True).returncode:
            return None
    except OSError:
        return None
    return Side(f"git {rev}:results/ ({sha[:12]})", rev=sha)


def reference_side(reference: str | Path | None = None) -> Side:
    """The reference: ``git:<rev>`` (``results/`` committed at ``rev``), a folder
    (:func:`locate`), or by default ``git:HEAD``, outside a checkout the working directory's
    ``results/``. ValueError when there is none."""
    text = None if reference is None else str(reference)
    if text is None or text.startswith("git:"):
        rev = "HEAD" if text is None else text[4:] or "HEAD"
        side = committed(rev)
        if side is not None:
            return side
        if text is not None:
            raise ValueError(f"no results/ committed at git revision {rev!r} of {REPO_ROOT}")
    return locate(reference)


def describe_side(side: Side) -> dict[str, Any]:
    """Where a side's results are and, per stage, the machine, hardware, commit, finish time."""
    stages = {}
    for stage in side.stages():
        prov = side.provenance(stage) or {}
        stages[stage] = {k: prov.get(k) for k in ("machine", "hardware", "git_commit",
                                                  "finished", "profile")}
    return {"source": side.label, "commit": side.rev, "stages": stages}


def machine_differences(reference: Side, reproduction: Side) -> tuple[dict, dict]:
    """Per stage on both sides, the :data:`MACHINE_FIELDS` that differ (``{stage: {field:
    [reference, reproduction]}}``) and those either side does not record (``{stage: [field]}``:
    results written before the field was)."""
    differ: dict[str, dict[str, list]] = {}
    unknown: dict[str, list[str]] = {}
    for stage in [s for s in reference.stages() if s in reproduction.stages()]:
        ref, rep = reference.provenance(stage) or {}, reproduction.provenance(stage) or {}
        for section, name in MACHINE_FIELDS:
            a, b = (ref.get(section) or {}).get(name), (rep.get(section) or {}).get(name)
            if a is None or b is None:
                unknown.setdefault(stage, []).append(name)
            elif a != b:
                differ.setdefault(stage, {})[name] = [a, b]
    return differ, unknown


def _complete(stage: str, recorded: dict[str, Any]) -> dict[str, Any]:
    """A recorded protocol with the knobs added since at its profile's value (as recorded
    when this checkout cannot build it: an unknown knob or a refused value)."""
    from dppt.protocols import make_protocol, protocol_dict

    knobs = {k: v for k, v in recorded.items() if k != "profile"}
    try:
        return protocol_dict(make_protocol(stage, recorded.get("profile", "paper"), **knobs))
    except ValueError:
        return recorded


def protocol_differences(reference: Side, reproduction: Side) -> dict[str, list[str]]:
    """Per stage on both sides, the protocol fields (``config.json``) whose values differ; a
    field one side's protocol did not have yet counts at its profile's value there."""
    differ = {}
    for stage in [s for s in reference.stages() if s in reproduction.stages()]:
        a, b = (_complete(stage, (_json(side.read(stage, "config.json")) or {}).get(
            "protocol", {})) for side in (reference, reproduction))
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        if keys:
            differ[stage] = keys
    return differ


def compute_classes(reference: Side, reproduction: Side) -> dict[str, list[str | None]]:
    """Per stage on both sides, ``[reference's, reproduction's]`` compute class
    (:func:`dppt.analysis.spread.compute_class_of`; None: not recorded)."""
    return {stage: [compute_class_of(reference.provenance(stage)),
                    compute_class_of(reproduction.provenance(stage))]
            for stage in reference.stages() if stage in reproduction.stages()}


def new_draw(classes: Mapping[str, list[str | None]], stage: str) -> bool:
    """Whether a stage's layers are other training draws on the two sides: their compute classes
    differ, or one side does not record its class. In one class training is deterministic, so
    the same code gives the same draw and the cells' own intervals judge it."""
    pair = classes.get(stage)
    return pair is not None and (None in pair or pair[0] != pair[1])
