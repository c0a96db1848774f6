"""``dppt verify``: does a reproduction agree with the committed reference, cell by cell?
(docs/design.md §9, *Verification*)

The *reproduction* (:func:`locate`; default the working tree's ``results/``) is compared with
the *reference* (:func:`reference_side`; default ``results/`` committed at git ``HEAD``, read
with ``git show``) on every cell of :data:`OUTPUTS`: Table I, Table II, the regime map, the
data-efficiency summary, the perception and behaviour metrics, the claims' verdicts.

A cell agrees when ``|reproduction − reference|`` is at most the cells' 95 % half-widths
``(ci_high − ci_low) / 2`` in quadrature (:func:`allowed_difference`), or within
:func:`tolerance` for a metric without an interval; NaN on both sides agrees, a cell on one
side only disagrees. Each file's SHA-256 is checked against its stage's provenance.
:func:`exit_status` is 1 when an output has fewer than :data:`MIN_AGREEMENT` of its cells
agreeing, a verdict changed or an output was altered; another machine or precision
(:data:`MACHINE_FIELDS`) is reported, never a failure. :func:`run` writes ``verification.json``.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dppt.analysis.spread import (
    MIN_DRAWS,
    binomial_half_width,
    compute_class_of,
    crossing_half_width,
    draw_spreads,
    leave_one_draw_out,
)
from dppt.io import REPO_ROOT, bytes_digest, in_checkout, workspace_root, write_json
from dppt.stats import difference_half_width, prediction_interval, t_interval

# ------------------------------------------------------------------------------ tolerances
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
#: columns of the perception and behaviour summaries that are settings or timings, not results
NOT_COMPARED = frozenset({"n_train_images", "precision", "dataset_seconds", "train_seconds",
                          "n_trajectories", "epochs"})
#: provenance fields that name the machine and the precision a stage ran on
MACHINE_FIELDS = (("machine", "cpu_model"), ("machine", "cpu_capability"),
                  ("machine", "bf16_native"), ("hardware", "device"),
                  ("hardware", "precision"))
#: the stages in the order of ``dppt.reproduce.stages.STAGES`` (which imports torch; tested)
STAGE_NAMES = ("behavior", "perception", "reaching", "robot_tasks", "regimes", "draws",
               "behavior_study")
VERIFICATION = "verification.json"

Key = tuple[tuple[str, Any], ...]
Values = dict[Key, tuple[float, float]]  #: cell key (with its metric) -> (value, half-width)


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


# ----------------------------------------------------------------------------------- sides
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


# ----------------------------------------------------------------------------------- cells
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


def _native(value: Any) -> Any:
    """A key value as plain Python: integral floats as int (``180.0`` and ``180`` alike)."""
    value = value.item() if isinstance(value, np.generic) else value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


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


# ------------------------------------------------------------------------ outputs as values
def _with_interval(frame: pd.DataFrame | None, keys: list[str], metric: str = "mean_reward"
                   ) -> Values | None:
    """A table's ``metric`` per row, with its half-width ``(ci_high - ci_low) / 2`` (NaN in a
    table without an interval)."""
    if frame is None:
        return None
    halves = ((frame["ci_high"] - frame["ci_low"]) / 2 if {"ci_low", "ci_high"} <= set(frame)
              else pd.Series(math.nan, index=frame.index))
    return {(*((k, _native(row[k])) for k in keys), ("metric", metric)):
            (float(row[metric]), float(half)) for (_, row), half in zip(frame.iterrows(), halves,
                                                                      strict=True)}


def _grouped(frame: pd.DataFrame, keys: list[str], metrics: list[str], prefix: Key = ()
             ) -> Values:
    """The mean over rows (seeds, trials) per ``keys`` of each metric, with its t half-width."""
    values: Values = {}
    for group, rows in frame.groupby(keys, sort=False):
        group = group if isinstance(group, tuple) else (group,)
        for metric in metrics:
            low, high = t_interval(rows[metric].to_numpy())
            values[(*prefix, *((k, _native(v)) for k, v in zip(keys, group, strict=True)),
                    ("metric", metric))] = (float(rows[metric].mean()), (high - low) / 2)
    return values


def table1(side: Side) -> Values | None:
    """Table I: ``mean_reward`` per (algorithm, variant, reward_type, targets, eval_reward)."""
    return _with_interval(side.table("reaching", "table1.csv"),
                          ["algorithm", "variant", "reward_type", "targets", "eval_reward"])


def table2(side: Side) -> Values | None:
    """Table II: ``mean_reward`` per (regime, task, distractors, perception_variant,
    trained_in, policy_search) (the columns a table has of these)."""
    frame = side.table("robot_tasks", "table2.csv")
    keys = ["regime", "task", "distractors", "perception_variant", "trained_in",
            "policy_search"]
    return None if frame is None else _with_interval(frame, [k for k in keys if k in frame])


def draws(side: Side) -> Values | None:
    """The model-draw study: ``mean_reward`` per (task, regime, policy_search, distractors,
    draw), each with its t interval over seeds (``per_draw.csv``)."""
    return _with_interval(side.table("draws", "per_draw.csv"),
                          ["task", "regime", "policy_search", "distractors", "draw"])


def regimes(side: Side) -> Values | None:
    """The regime map: robot ``mean_reward`` per (task, placement, attempts, max_kl) over seeds
    and reaching rewards (every column but the keys and ``trial``) per (n_targets, max_kl)
    over trials, each with its t interval (:func:`dppt.stats.t_interval`)."""
    robot, reaching = side.table("regimes", "robot.csv"), side.table("regimes", "reaching.csv")
    if robot is None and reaching is None:
        return None
    values: Values = {}
    if robot is not None:
        values |= _grouped(robot, ["task", "placement", "attempts", "max_kl"], ["mean_reward"],
                           (("map", "robot"),))
    if reaching is not None:
        keys = ["n_targets", "max_kl"]
        metrics = [c for c in reaching if c not in (*keys, "trial")]
        values |= _grouped(reaching, keys, metrics, (("map", "reaching"),))
    return values


#: efficiency-summary columns that are settings, not results
EFFICIENCY_SETTINGS = frozenset({"paper", "n_seeds", "max_attempts"})
#: summary columns whose interval over seeds ``efficiency.csv`` gives, and at which budget
BUDGETS: dict[str, Callable[[pd.Series], Any]] = {
    "at_180": lambda mean: 180, "best_mean_reward": lambda mean: mean.idxmax(),
    "final": lambda mean: mean.index.max()}


def efficiency(side: Side) -> Values | None:
    """The data-efficiency summary per (task, policy_search), each result column a cell with its
    spread over seeds: mean rewards (``at_180``, ``best_mean_reward``, ``final``) with the
    summary's ``<column>_ci_low``/``_ci_high`` where it has them, else the t interval at that
    budget over the seeds of ``efficiency.csv``; the seeds reaching the paper's score with the
    binomial half-width of a count over seeds (:func:`dppt.analysis.spread.binomial_half_width`);
    the attempts to it (``attempts_to_paper``, ``median_seed_attempts``) with a bootstrap over
    the seeds of ``efficiency.csv`` (:func:`dppt.analysis.spread.crossing_half_width`; never
    reached counts as one evaluation interval past the budget). Without ``efficiency.csv``,
    the attempts fall back to :func:`tolerance`."""
    summary = side.table("robot_tasks", "efficiency_summary.csv")
    if summary is None:
        return None
    curve = side.table("robot_tasks", "efficiency.csv")
    metrics = [c for c in summary if c not in ("task", "policy_search", *EFFICIENCY_SETTINGS)
               and not c.endswith(("_ci_low", "_ci_high"))
               and pd.api.types.is_numeric_dtype(summary[c])]
    values: Values = {}
    for _, row in summary.iterrows():
        task, search = row["task"], row["policy_search"]
        runs = None if curve is None else curve[(curve.task == task)
                                                & (curve.policy_search == search)]
        for metric in metrics:
            value = float(row[metric])
            if f"{metric}_ci_low" in summary and f"{metric}_ci_high" in summary:
                half = (row[f"{metric}_ci_high"] - row[f"{metric}_ci_low"]) / 2
            elif metric == "seeds_reaching" and "n_seeds" in summary:
                half = binomial_half_width(float(row[metric]), float(row["n_seeds"]))
            elif metric in CROSSINGS and runs is not None and not runs.empty and "paper" in row:
                step = float(np.diff(np.unique(runs.attempts)).min()) if runs.attempts.nunique(
                    ) > 1 else float(runs.attempts.max())
                censor = float(runs.attempts.max()) + step
                half = crossing_half_width(runs, float(row["paper"]), censor,
                                           per_seed=metric == "median_seed_attempts")
                value = censor if math.isnan(value) else value
            else:
                half = _half_at(runs, BUDGETS.get(metric))
            values[(("task", task), ("policy_search", search), ("metric", metric))] = (
                value, float(half))
    return values


#: outputs whose cells depend on a trained layer's draw: in another compute class, a cell of
#: these without a draw spread is marked :data:`NO_SPREAD`
LAYERED = frozenset({"table2", "efficiency", "perception", "behavior", "draws"})
#: summary columns that are a first crossing of the paper's score (a bootstrap over seeds)
CROSSINGS = ("attempts_to_paper", "median_seed_attempts")


def _half_at(runs: pd.DataFrame | None, budget: Callable[[pd.Series], Any] | None) -> float:
    """The t half-width over seeds of the mean reward at the budget ``budget`` picks from the
    mean curve (NaN without runs, a budget or that budget among them)."""
    if runs is None or budget is None or runs.empty:
        return math.nan
    at = budget(runs.groupby("attempts").mean_reward.mean())
    low, high = t_interval(runs[runs.attempts == at].mean_reward.to_numpy())
    return (high - low) / 2


def _metrics(frame: pd.DataFrame | None, key: str) -> Values | None:
    """Every numeric result column of a summary per ``key`` row, without an interval."""
    if frame is None:
        return None
    columns = [c for c in frame if c != key and c not in NOT_COMPARED
               and pd.api.types.is_numeric_dtype(frame[c])]
    return {((key, _native(row[key])), ("metric", c)): (float(row[c]), math.nan)
            for _, row in frame.iterrows() for c in columns}


def perception(side: Side) -> Values | None:
    """Perception: read-out errors (cm), shares over 3 cm, reconstruction loss per variant."""
    return _metrics(side.table("perception", "summary.csv"), "variant")


def behavior(side: Side) -> Values | None:
    """Behaviour: reconstruction and coverage (cm), prior fractions, active units per VAE."""
    return _metrics(side.table("behavior", "summary.csv"), "behavior")


def behavior_study(side: Side) -> Values | None:
    """The behaviour-model study: each model's reaching ``mean_reward`` per (model, algorithm,
    reward_type, targets) with its t interval over trials (``scores.csv``), and the reaching
    factors' novel-target means per (region_area, init_std) with theirs."""
    scores = side.table("behavior_study", "scores.csv")
    factors = side.table("behavior_study", "factors_summary.csv")
    if scores is None and factors is None:
        return None
    values: Values = {}
    if scores is not None:
        values |= _with_interval(scores, ["model", "algorithm", "reward_type", "targets"]) or {}
    if factors is not None:
        values |= _with_interval(factors, ["region_area", "init_std"], "novel_reward") or {}
    return values


#: output name -> (the stage it comes from, where its cells are, how a side's are read)
OUTPUTS: dict[str, tuple[str, str, Callable[[Side], Values | None]]] = {
    "table1": ("reaching", "reaching/table1.csv", table1),
    "table2": ("robot_tasks", "robot_tasks/table2.csv", table2),
    "regimes": ("regimes", "regimes/robot.csv, regimes/reaching.csv", regimes),
    "efficiency": ("robot_tasks", "robot_tasks/efficiency_summary.csv", efficiency),
    "perception": ("perception", "perception/summary.csv", perception),
    "behavior": ("behavior", "behavior/summary.csv", behavior),
    "draws": ("draws", "draws/per_draw.csv", draws),
    "behavior_study": ("behavior_study", "behavior_study/scores.csv, "
                       "behavior_study/factors_summary.csv", behavior_study),
}
CLAIM_STAGES = ("reaching", "robot_tasks", "regimes")  #: the stages the claims are read from


def verdicts(side: Side) -> dict[str, str] | None:
    """Each claim's verdict: ``<results>/claims.csv``, else computed from the stage folders
    (:func:`dppt.analysis.claims.claims`), None when neither is possible."""
    data = side.read(None, "claims.csv")
    if data is not None:
        frame = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False)
        if not {"claim", "verdict"} <= set(frame):
            return None
    elif side.rev is None and all(s in side.stage_dirs for s in CLAIM_STAGES):
        from dppt.analysis.claims import claims

        anchor = side.results or Path(side.stage_dirs["reaching"]).parent
        frame = claims(anchor, side.stage_dirs)
    else:
        return None
    return dict(zip(frame["claim"], frame["verdict"], strict=True))


# ---------------------------------------------------------------------------- the report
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


def _describe(side: Side) -> dict[str, Any]:
    """Where a side's results are and, per stage, the machine, hardware, commit, finish time."""
    stages = {}
    for stage in side.stages():
        prov = side.provenance(stage) or {}
        stages[stage] = {k: prov.get(k) for k in ("machine", "hardware", "git_commit",
                                                  "finished", "profile")}
    return {"source": side.label, "commit": side.rev, "stages": stages}


def _machines(reference: Side, reproduction: Side) -> tuple[dict, dict]:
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


def _protocols(reference: Side, reproduction: Side) -> dict[str, list[str]]:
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


#: a cell's rule in another compute class where the reference has no draws of it
NO_SPREAD = "interval, no draw spread"
#: the three outcomes of a verification (``record["outcome"]``; :func:`exit_status`)
IDENTICAL, WITHIN, DISAGREES = "identical", "agrees within intervals", "disagrees"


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
    differ, unknown = _machines(reference, reproduction)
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
    protocols = _protocols(reference, reproduction)
    outcome = (IDENTICAL if identical and agree else WITHIN if agree else DISAGREES)
    return {"outcome": outcome, "outputs": outputs, "verdicts_changed": changed,
            "compute_classes": classes,
            "draw_rule": {"stages": sorted(s for s in classes if new_draw(classes, s)),
                          "cells": {n: len(c) for n, c in spreads.items()},
                          "false_alarms": leave_one_draw_out(spreads)},
            "reference": _describe(reference), "reproduction": _describe(reproduction),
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


# ------------------------------------------------------------------------------ printing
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


__all__ = ["DISAGREES", "IDENTICAL", "MIN_AGREEMENT", "OUTPUTS", "WITHIN", "Cell", "Side",
           "allowed_difference", "class_notes", "compare", "committed", "compute_classes",
           "exit_status", "format_report", "locate", "new_draw", "reference_side", "tolerance",
           "verify", "write_verification"]
