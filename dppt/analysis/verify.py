"""``dppt verify``: does a reproduction agree with the committed reference, cell by cell?
(docs/design.md §9, *Verification*)

The *reproduction* (:func:`locate`; default the working tree's ``results/``) is compared with
the *reference* (:func:`reference_side`; default ``results/`` committed at git ``HEAD``) by
:func:`verify` on every cell of :data:`OUTPUTS`: reading the two sides is
:mod:`dppt.analysis.sides` and :mod:`dppt.analysis.cells`, comparing them
:mod:`dppt.analysis.compare`. This module reports the record: :func:`format_report`,
:func:`write_verification` (``verification.json``) and :func:`exit_status`, which is 1 when an
output has fewer than :data:`MIN_AGREEMENT` of its cells agreeing, a verdict changed or an
output was altered; another machine or precision is reported, never a failure.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dppt.analysis.cells import OUTPUTS
from dppt.analysis.compare import (
    DISAGREES,
    IDENTICAL,
    MIN_AGREEMENT,
    NO_SPREAD,
    WITHIN,
    Cell,
    allowed_difference,
    compare,
    tolerance,
    verify,
)
from dppt.analysis.sides import (
    STAGE_NAMES,
    VERIFICATION,
    Side,
    committed,
    compute_classes,
    locate,
    new_draw,
    reference_side,
)
from dppt.io import write_json


def _cell_line(name: str, cell: Mapping[str, Any]) -> str:
    where = "/".join(str(v) for v in cell["cell"].values())
    if cell["missing"]:
        return f"  {name} {where} {cell['metric']}: missing in the {cell['missing']}"

    def number(v: float | None) -> str:
        return "nan" if v is None else f"{v:.4g}"

    if cell.get("rule") == "draws":
        draws = ", ".join(number(v) for v in cell["draws"])
        return (f"  {name} {where} {cell['metric']}: reproduction "
                f"{number(cell['reproduction'])} outside the reference's draw spread "
                f"{number(cell['centre'])} ± {number(cell['spread'])} (draws {draws}) and "
                f"beyond its own interval, |diff| {number(cell['diff'])} > allowed "
                f"{number(cell['allowed'])}")
    return (f"  {name} {where} {cell['metric']}: reference {number(cell['reference'])}, "
            f"reproduction {number(cell['reproduction'])}, |diff| {number(cell['diff'])} > "
            f"allowed {number(cell['allowed'])}"
            + (" (another draw, but the reference has no draws of this cell: judged by its "
               "interval or the stated tolerance)" if cell.get("rule") == NO_SPREAD else ""))


def class_notes(record: Mapping[str, Any]) -> list[str]:
    """What the report says about the compute classes (precision and instruction set) of the two
    sides, and which outputs were judged by the reference's draws."""
    pairs: dict[tuple[str, str], list[str]] = {}
    for stage, (a, b) in record.get("compute_classes", {}).items():
        pairs.setdefault((str(b or "unrecorded"), str(a or "unrecorded")), []).append(stage)
    notes = [f"Computed in {b}; the reference in {a} ({', '.join(stages)})."
             for (b, a), stages in sorted(pairs.items())]
    rule = record.get("draw_rule") or {}
    judged = {n: o["rules"]["draws"] for n, o in record["outputs"].items()
              if o.get("rules", {}).get("draws")}
    if judged:
        alarms = rule.get("false_alarms") or {}
        notes.append("Another compute class trains other draws of the layers: "
                     + ", ".join(f"{n} ({k} cells)" for n, k in judged.items())
                     + " judged by the 95 % prediction interval of one new draw from the "
                     "reference's draws (the draws stage); the other cells by their intervals "
                     "or the stated tolerances. Leaving one draw out, the rule flags "
                     f"{alarms.get('outside')} of the reference's {alarms.get('checks')} own "
                     "draws.")
    elif rule.get("stages"):
        notes.append("Another compute class, but the reference has no draws stage: every cell "
                     "is judged by its intervals or the stated tolerances.")
    return notes


def machine_notes(record: Mapping[str, Any]) -> list[str]:
    """What the report says about the machines: regenerated elsewhere, or cannot tell."""
    notes = []
    if record["machine_differences"]:
        parts = [f"{stage}: " + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in fields.items())
                 for stage, fields in sorted(record["machine_differences"].items())]
        notes.append("The results were regenerated on another machine or precision than the "
                     "reference (" + "; ".join(parts) + "): cells are compared against their "
                     "intervals, not for equality.")
    by_fields: dict[tuple[str, ...], list[str]] = {}
    for stage, fields in record["machine_unknown"].items():
        by_fields.setdefault(tuple(fields), []).append(stage)
    for fields, stages in by_fields.items():
        notes.append(f"{', '.join(stages)}: the provenance of one side or both does not record "
                     f"{', '.join(fields)} (written before it was): whether the machine differs "
                     "in those cannot be told.")
    return notes


def format_report(record: Mapping[str, Any]) -> str:
    """The printed report: one row per output (agreed / total, worst cell), the disagreeing
    cells worst first, changed verdicts, notes on machines and protocols, the verdict."""
    lines = [f"dppt verify: {record['reproduction']['source']} against "
             f"{record['reference']['source']}"]
    if record["itself"]:
        lines.append("The reproduction is the reference itself: it agrees trivially.")
    elif record.get("same_bytes", record["identical"]):
        lines.append("The reproduction's tables are byte-identical to the reference's "
                     "(nothing was regenerated, or it was regenerated exactly).")
    rows = [("output", "agreed", "total", "share", "worst cell (|diff| / allowed)")]
    for name, out in record["outputs"].items():
        if "skipped" in out:
            rows.append((name, "-", "-", "-", f"skipped: {out['skipped']}"))
            continue
        worst = out["worst"][0] if out["worst"] else None
        text = ""
        if name == "claims":
            text = (f"{worst['claim'][:40]}: {worst['reference']} -> {worst['reproduction']}"
                    if worst else "every verdict the same")
        elif worst and worst["ratio"] == 0:
            text = "every cell equal"
        elif worst:
            ratio = "missing" if worst["missing"] else (
                "inf" if worst["ratio"] is None else f"{worst['ratio']:.2f}")
            text = "/".join(str(v) for v in worst["cell"].values()) + \
                f" {worst['metric']} ({ratio})"
        rows.append((name, str(out["agreed"]), str(out["total"]),
                     f"{100 * out['fraction']:.0f} %", text))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for row in rows:
        lines.append("  ".join([row[0].ljust(widths[0]),
                                *(row[i].rjust(widths[i]) for i in (1, 2, 3)), row[4]]))
    bad = [(n, c) for n, o in record["outputs"].items() if n != "claims"
           for c in o.get("disagreeing", [c for c in o["worst"] if not c["agrees"]])]
    if bad:
        lines.append("Disagreeing cells, worst first:")
        lines += [_cell_line(n, c) for n, c in bad]
    lines += [f"Verdict changed: {c['claim']}: {c['reference']} -> {c['reproduction']}"
              for c in record["verdicts_changed"]]
    lines += [f"Altered: {a}" for a in record["altered"]]
    lines += machine_notes(record)
    lines += class_notes(record)
    for stage, keys in sorted(record["protocol_differs"].items()):
        lines.append(f"{stage}: the reproduction ran another protocol ({', '.join(keys)}): "
                     "its cells are not expected to agree.")
    failing = [n for n, o in record["outputs"].items() if not o["passes"]]
    if not record.get("replication", True) and not record["altered"]:
        lines.append("NOT A REPLICATION: the reproduction ran another protocol than the "
                     "reference, so its cells were compared for information only (exit 0).")
    outcome = record.get("outcome", WITHIN if record["agrees"] else DISAGREES)
    lines.append("IDENTICAL: every compared cell equals the reference's exactly (settings and "
                 "timings are not compared), and no verdict changed." if outcome == IDENTICAL else
                 "AGREES within intervals: every output has at least "
                 f"{100 * record['min_agreement']:.0f} % of its cells within the allowed "
                 "difference and no verdict changed." if record["agrees"] else
                 "DISAGREES: " + "; ".join(
                     [*(f"{n} below {100 * record['min_agreement']:.0f} %" for n in failing),
                      *(["verdicts changed"] if record["verdicts_changed"] else []),
                      *(["outputs altered"] if record["altered"] else [])]) + ".")
    return "\n".join(lines)


def write_verification(record: Mapping[str, Any], path: str | Path) -> Path:
    """Write the record as strict JSON (no NaN) to ``path``, atomically."""
    return write_json(path, dict(record), allow_nan=False)


def exit_status(record: Mapping[str, Any], expect: str | None = None) -> int:
    """0 when the reproduction agrees (identical, or within intervals), 1 when it disagrees (a
    machine difference alone is 0). ``expect="identical"`` (``dppt verify --expect identical``)
    also makes 1 of "agrees within intervals": for a run in the reference's compute class.

    A reproduction of another protocol (``replication`` False: the code's defaults changed
    since the reference) is compared for information: 0 unless an output was altered.
    """
    if expect not in (None, IDENTICAL, WITHIN):
        raise ValueError(f"expect must be {IDENTICAL!r} or {WITHIN!r}, got {expect!r}")
    if not record.get("replication", True):
        return 1 if record["altered"] else 0
    if expect == IDENTICAL and not (record["identical"] or record["itself"]):
        return 1
    return 0 if record["agrees"] else 1


__all__ = ["DISAGREES", "IDENTICAL", "MIN_AGREEMENT", "OUTPUTS", "STAGE_NAMES", "VERIFICATION",
           "WITHIN", "Cell", "Side", "allowed_difference", "class_notes", "compare", "committed",
           "compute_classes", "exit_status", "format_report", "locate", "new_draw",
           "reference_side", "tolerance", "verify", "write_verification"]
