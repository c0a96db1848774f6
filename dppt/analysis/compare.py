"""Comparing the two sides of ``dppt verify`` cell by cell (docs/design.md §9, *Verification*).

A cell agrees when ``|reproduction − reference|`` is at most the cells' 95 % half-widths
``(ci_high − ci_low) / 2`` in quadrature (:func:`allowed_difference`), or within
:func:`tolerance` for a metric without an interval; NaN on both sides agrees, a cell on one side
only disagrees. In another compute class, a cell the reference's draws stage measured is judged
by their spread (:class:`Cell`). :func:`verify` compares every output of
:data:`dppt.analysis.cells.OUTPUTS` and the claims' verdicts, and gives the outcome:
:data:`IDENTICAL`, :data:`WITHIN` or :data:`DISAGREES`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dppt.analysis.cells import LAYERED, OUTPUTS, Key, Values, verdicts
from dppt.analysis.sides import (
    Side,
    compute_classes,
    describe_side,
    machine_differences,
    new_draw,
    protocol_differences,
)
from dppt.analysis.spread import (
    MIN_DRAWS,
    draw_spreads,
    leave_one_draw_out,
)
from dppt.stats import difference_half_width, prediction_interval

MIN_AGREEMENT = 0.9  #: an output fails below this share of agreeing cells (95 % expected)

#: reward cells with no interval on either side (single seeds): the claims' "reaches the value"
REWARD_TOLERANCE = 0.05

#: errors in cm (perception read-out, behaviour): bf16 against float32 training moved the
#: perception median by 20 % (0.41 against 0.49 cm, docs/design.md §6)
CM_RELATIVE = 0.25

CM_ABSOLUTE = 0.2  #: floor in cm for near-zero errors: 2 mm, far under the 3 cm failure bar

#: shares and fractions: two 95 % binomial half-widths of a share near 0.1 over the 200
#: held-out perception images, in quadrature (sqrt(2) · 1.96 · sqrt(0.1 · 0.9 / 200))
FRACTION_TOLERANCE = 0.06

LOSS_RELATIVE = 0.25  #: reconstruction losses: as the errors in cm

LOSS_ABSOLUTE = 2e-4  #: two units of the fourth decimal the perception summary rounds to

UNITS_TOLERANCE = 1  #: active VAE units: one unit near the 0.01 variance bar may fall either side

#: attempts to the paper's score: one evaluation interval (5 iterations × 12 attempts), the
#: resolution at which the efficiency curve locates a crossing
ATTEMPTS_TOLERANCE = 60

SEEDS_TOLERANCE = 1  #: seeds reaching the score: one seed near the bar may cross either way

#: a relative floor on every allowed difference: the CSV tables hold about six significant
#: digits, so two runs that differ by less may print different last digits
ROUNDING = 1e-5

WORST = 5  #: worst cells kept per output


def tolerance(metric: str, reference: float) -> float:
    """The allowed |difference| of a cell without an interval on either side, by metric name.

    Errors in cm (``*_cm*``) and reconstruction losses: relative to the reference with an
    absolute floor; shares and fractions: absolute; ``active_units``, attempts and seeds: one
    unit, one evaluation interval, one seed; anything else (rewards): :data:`REWARD_TOLERANCE`.
    """
    size = abs(reference) if math.isfinite(reference) else 0.0
    if metric.startswith("recon_loss"):
        return max(LOSS_ABSOLUTE, LOSS_RELATIVE * size)
    if "_cm" in metric:
        return max(CM_ABSOLUTE, CM_RELATIVE * size)
    if "fraction" in metric or metric.startswith("share_") or metric == "success_rate":
        return FRACTION_TOLERANCE
    if metric == "active_units":
        return UNITS_TOLERANCE
    if metric == "seeds_reaching":
        return SEEDS_TOLERANCE
    if "attempts" in metric:
        return ATTEMPTS_TOLERANCE
    return REWARD_TOLERANCE


@dataclass(frozen=True)
class Cell:
    """One compared number: its key (with ``metric``), both values, the allowed |difference|
    (half-width of the difference, or a tolerance) and which side lacks it (``missing``).

    A cell judged by the reference's draws (:func:`dppt.analysis.spread.draw_spreads`) also has
    ``draws``, their values, ``centre``, their mean, and ``spread``, the half-width of the 95 %
    prediction interval of one new draw: it agrees when ``|reproduction − centre| <= spread``,
    or when ``|diff| <= allowed`` as a rerun of the reference's own draw would (a new draw
    varies at least as much as its seeds; three draws can underestimate that).
    """

    key: Key
    reference: float
    reproduction: float
    allowed: float
    missing: str | None = None
    centre: float | None = None
    spread: float | None = None
    draws: tuple[float, ...] | None = None

    @property
    def diff(self) -> float:
        """``|reproduction - reference|``: 0 for equal values or NaN on both sides, inf for a
        missing cell or NaN on one side."""
        a, b = self.reference, self.reproduction
        if self.missing or math.isnan(a) != math.isnan(b):
            return math.inf
        return 0.0 if a == b or math.isnan(a) else abs(b - a)

    @property
    def ratio(self) -> float:
        """``|diff| / allowed``, or for a cell judged by draws the smaller of that and
        ``|reproduction − centre| / spread`` (0 for equal values, inf for a missing or
        one-sided NaN cell): at most 1 where the cell agrees."""
        diff = self.diff
        if diff == 0:
            return 0.0
        ratio = diff / self.allowed if self.allowed > 0 else math.inf
        if self.spread is not None and math.isfinite(diff) and self.centre is not None:
            distance = abs(self.reproduction - self.centre)
            ratio = min(ratio, distance / self.spread if self.spread > 0 else math.inf)
        return ratio

    @property
    def agrees(self) -> bool:
        return self.diff <= self.allowed or self.ratio <= 1

    @property
    def rule(self) -> str:
        """``draws`` (the reference's draw spread) or ``interval`` (the cells' own intervals or a
        tolerance)."""
        return "interval" if self.draws is None else "draws"

    def record(self) -> dict[str, Any]:
        record = {"cell": {k: v for k, v in self.key if k != "metric"},
                  "metric": dict(self.key)["metric"], "reference": _finite(self.reference),
                  "reproduction": _finite(self.reproduction), "diff": _finite(self.diff),
                  "allowed": _finite(self.allowed), "ratio": _finite(self.ratio),
                  "agrees": self.agrees, "missing": self.missing, "rule": self.rule}
        if self.draws is not None:
            record |= {"centre": _finite(self.centre), "spread": _finite(self.spread),
                       "draws": [_finite(v) for v in self.draws]}
        return record


def _finite(value: float) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def allowed_difference(reference: tuple[float, float], reproduction: tuple[float, float],
                       metric: str) -> float:
    """The allowed |difference| of two ``(value, half-width)`` estimates of a cell.

    Both half-widths known: combined in quadrature (two independent estimates,
    :func:`dppt.stats.difference_half_width`); one known (the other side has one seed or
    trial): that one for both sides; none: :func:`tolerance` of ``metric``. Never below the
    rounding of the tables (:data:`ROUNDING`, relative to the reference, at least 1).
    """
    (value, half_a), (_, half_b) = reference, reproduction
    halves = [h for h in (half_a, half_b) if math.isfinite(h)]
    if len(halves) == 2:
        allowed = float(difference_half_width(half_a, half_b))
    elif halves:
        allowed = float(difference_half_width(halves[0], halves[0]))
    else:
        allowed = tolerance(metric, value)
    return max(allowed, ROUNDING * max(1.0, abs(value) if math.isfinite(value) else 0.0))


def compare(reference: Values, reproduction: Values,
            draws: Mapping[Key, np.ndarray] | None = None) -> list[Cell]:
    """Every cell of either side, in the reference's order then the reproduction's extra ones.

    Every cell is allowed :func:`allowed_difference`; one with the reference's draws in
    ``draws`` (at least :data:`dppt.analysis.spread.MIN_DRAWS` finite) may also lie anywhere in
    the prediction interval of one new draw (:func:`dppt.stats.prediction_interval`, never
    narrower than :data:`ROUNDING`): :class:`Cell`.
    """
    cells = []
    for key in [*reference, *(k for k in reproduction if k not in reference)]:
        metric = dict(key)["metric"]
        if key not in reproduction or key not in reference:
            missing = "reproduction" if key not in reproduction else "reference"
            cells.append(Cell(key, reference.get(key, (math.nan,))[0],
                              reproduction.get(key, (math.nan,))[0], 0.0, missing))
            continue
        allowed = allowed_difference(reference[key], reproduction[key], metric)
        values = None if draws is None else draws.get(key)
        if values is not None and np.isfinite(values).sum() >= MIN_DRAWS:
            centre, half = prediction_interval(values)
            cells.append(Cell(key, reference[key][0], reproduction[key][0], allowed,
                              centre=centre, spread=max(half, ROUNDING * max(1.0, abs(centre))),
                              draws=tuple(float(v) for v in values)))
        else:
            cells.append(Cell(key, reference[key][0], reproduction[key][0], allowed))
    return cells


def _summary(cells: list[Cell], source: str, min_agreement: float, new_draws: bool = False
             ) -> dict[str, Any]:
    """An output's counts, worst cells and every disagreeing cell; with ``new_draws`` (another
    compute class) a cell without a draw spread says so (``"rule": "interval, no draw
    spread"``: its own interval or stated tolerance judged a value that is another draw)."""
    agreed = sum(c.agrees for c in cells)

    def record(cell: Cell) -> dict[str, Any]:
        out = cell.record()
        if new_draws and cell.draws is None:
            out["rule"] = NO_SPREAD
        return out

    worst = sorted(cells, key=lambda c: (c.agrees, -c.ratio))[:WORST]
    fraction = agreed / len(cells) if cells else 1.0
    return {"source": source, "agreed": agreed, "total": len(cells),
            "fraction": round(fraction, 4), "passes": fraction >= min_agreement,
            "missing": sum(c.missing is not None for c in cells),
            "rules": {r: sum(c.rule == r for c in cells) for r in ("draws", "interval")},
            "identical": all(c.diff == 0 and c.missing is None for c in cells),
            "worst": [record(c) for c in worst],
            "disagreeing": [record(c) for c in sorted(cells, key=lambda c: -c.ratio)
                            if not c.agrees]}


def _skipped(source: str, reason: str) -> dict[str, Any]:
    return {"source": source, "agreed": 0, "total": 0, "fraction": None, "passes": True,
            "missing": 0, "worst": [], "skipped": reason}


#: a cell's rule in another compute class where the reference has no draws of it
NO_SPREAD = "interval, no draw spread"

#: the three outcomes of a verification (``record["outcome"]``; :func:`exit_status`)
IDENTICAL, WITHIN, DISAGREES = "identical", "agrees within intervals", "disagrees"


def verify(reproduction: Side, reference: Side, min_agreement: float = MIN_AGREEMENT
           ) -> dict[str, Any]:
    """Compare ``reproduction`` with ``reference`` cell by cell: the ``verification.json`` record.

    ``{"outputs": {name: {"agreed", "total", "fraction", "passes", "missing", "source",
    "worst": [cell records, worst first], ("skipped": why)}}, "verdicts_changed": [{"claim",
    "reference", "reproduction"}], "reference"/"reproduction": {"source", "commit", "stages":
    {stage: {"machine", "hardware", "git_commit", "finished", "profile"}}}, "same_machine",
    "machine_differences", "machine_unknown", "protocol_differs", "altered", "identical",
    "same_bytes", "itself", "agrees", "outcome", "compute_classes", "draw_rule", ...}``.
    ``identical``: every compared cell equals the reference's exactly and no verdict changed
    (the settings and timings columns, :data:`NOT_COMPARED`, are never compared);
    ``same_bytes``: every compared file is byte for byte the reference's; ``outcome``:
    :data:`IDENTICAL`, :data:`WITHIN` or :data:`DISAGREES`. An output of a stage absent on
    either side is skipped (no cells, it does not fail); ``agrees`` is False when an output's
    agreed share is below ``min_agreement``, a verdict changed (or a claim is on one side only)
    or a file is altered.
    """
    if not 0 <= min_agreement <= 1:
        raise ValueError(f"min_agreement must be in [0, 1], got {min_agreement!r}")
    outputs: dict[str, Any] = {}
    ref_stages, rep_stages = set(reference.stages()), set(reproduction.stages())
    spreads = draw_spreads(reference) if "draws" in ref_stages else {}
    classes = compute_classes(reference, reproduction)
    for name, (stage, source, read) in OUTPUTS.items():
        if stage not in ref_stages or stage not in rep_stages:
            side = "reference" if stage not in ref_stages else "reproduction"
            outputs[name] = _skipped(source, f"stage {stage} is not in the {side}")
            continue
        ref_values, rep_values = read(reference), read(reproduction)
        if ref_values is None and rep_values is None:
            outputs[name] = _skipped(source, "on neither side")
            continue
        other = new_draw(classes, stage)
        cells = compare(ref_values or {}, rep_values or {}, spreads.get(name) if other else None)
        outputs[name] = _summary(cells, source, min_agreement, other and name in LAYERED)
    ref_claims, rep_claims = verdicts(reference), verdicts(reproduction)
    changed = []
    if ref_claims is None or rep_claims is None:
        outputs["claims"] = _skipped("claims.csv", "no claims table in the " + (
            "reference" if ref_claims is None else "reproduction"))
    else:
        claims = list(dict.fromkeys([*ref_claims, *rep_claims]))
        changed = [{"claim": c, "reference": ref_claims.get(c),
                    "reproduction": rep_claims.get(c)} for c in claims
                   if ref_claims.get(c) != rep_claims.get(c)]
        total = len(claims)
        outputs["claims"] = {"source": "claims.csv", "agreed": total - len(changed),
                             "total": total, "fraction": round(1 - len(changed) / total, 4)
                             if total else 1.0, "passes": not changed,
                             "missing": sum(None in (c["reference"], c["reproduction"])
                                            for c in changed), "worst": changed[:WORST]}
    differ, unknown = machine_differences(reference, reproduction)
    seen = {k for side in (reference, reproduction) for k, v in side._bytes.items()
            if v is not None and k[1] != "provenance.json"}
    same_bytes = all(reference.read(*k) == reproduction.read(*k) for k in seen)
    identical = not changed and all(o.get("identical", True) for o in outputs.values())
    itself = (reference.rev is None and reproduction.rev is None
              and reference.results == reproduction.results
              and {k: Path(v).resolve() for k, v in reference.stage_dirs.items()}
              == {k: Path(v).resolve() for k, v in reproduction.stage_dirs.items()})
    altered = list(dict.fromkeys(reference.altered + reproduction.altered))
    agree = (all(o["passes"] for o in outputs.values()) and not changed and not altered)
    protocols = protocol_differences(reference, reproduction)
    outcome = (IDENTICAL if identical and agree else WITHIN if agree else DISAGREES)
    return {"outcome": outcome, "outputs": outputs, "verdicts_changed": changed,
            "compute_classes": classes,
            "draw_rule": {"stages": sorted(s for s in classes if new_draw(classes, s)),
                          "cells": {n: len(c) for n, c in spreads.items()},
                          "false_alarms": leave_one_draw_out(spreads)},
            "reference": describe_side(reference), "reproduction": describe_side(reproduction),
            "same_machine": not differ, "machine_differences": differ,
            "machine_unknown": unknown, "protocol_differs": protocols,
            "replication": not protocols, "altered": altered, "identical": identical,
            "same_bytes": same_bytes,
            "itself": itself,
            "min_agreement": min_agreement, "agrees": agree,
            "rule": "|reproduction - reference| <= sqrt(h_ref^2 + h_rep^2), h = (ci_high - "
                    "ci_low) / 2 (95 % intervals of two independent estimates); without "
                    "intervals, the stated tolerances",
            "tolerances": {"reward": REWARD_TOLERANCE, "cm_relative": CM_RELATIVE,
                           "cm_absolute": CM_ABSOLUTE, "fraction": FRACTION_TOLERANCE,
                           "loss_relative": LOSS_RELATIVE, "loss_absolute": LOSS_ABSOLUTE,
                           "active_units": UNITS_TOLERANCE, "attempts": ATTEMPTS_TOLERANCE,
                           "seeds": SEEDS_TOLERANCE},
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
