"""Statistics shared by every experiment: Student-t intervals of a mean (docs/design.md §11).

The paper reports single runs without intervals. The reproduction runs several trials or seeds
per cell and reports the mean over them with a 95 % Student-t interval: ``mean ± t(n-1) · s/√n``
over the per-trial or per-seed means (``s`` with ``ddof=1``). A difference between two cells
paired by seed (common random numbers) is the same interval over the per-seed differences.
Two intervals from independent runs are compared by :func:`difference_half_width`. Runs
crossed over two random factors (training draws of the layers x seeds, every draw run on the
same seeds) are decomposed by :func:`crossed_components`. Across a family of models, a measure's
association with a score is :func:`rank_correlation` (Spearman, with the Bonett-Wright
interval) and :func:`slope_interval` (least squares, with the t interval of the slope).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _stats

LEVEL = 0.95


def t_interval(values: Sequence[float] | np.ndarray, level: float = LEVEL
               ) -> tuple[float, float]:
    """The Student-t interval of the mean of ``values`` (one per trial or seed).

    ``(nan, nan)`` for fewer than two values; ``(mean, mean)`` when they are all equal.
    """
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2:
        return float("nan"), float("nan")
    mean = float(values.mean())
    half = float(_stats.t.ppf(0.5 + level / 2, len(values) - 1)
                 * values.std(ddof=1) / np.sqrt(len(values)))
    return mean - half, mean + half


def difference_half_width(half_a: float | np.ndarray, half_b: float | np.ndarray
                          ) -> float | np.ndarray:
    """The half-width of the interval of a difference of two independent estimates.

    The two 95 % half-widths combined in quadrature, ``sqrt(a² + b²)``.
    """
    return np.hypot(half_a, half_b)


@dataclass(frozen=True)
class CrossedComponents:
    """The two-way random-effects decomposition of a draws x seeds table of cell means."""

    mean: float  #: the grand mean
    draw_sd: float  #: the between-draw standard deviation, sqrt(max(0, (MS_d - MS_e) / S))
    seed_sd: float  #: the between-seed standard deviation within a draw (pooled, ddof=1)
    draw_p: float  #: the F test of no draw effect, MS_d / MS_e on (D-1, (D-1)(S-1)) df
    low: float  #: the interval of the mean over new draws *and* new seeds
    high: float
    df: float  #: its Satterthwaite degrees of freedom


def crossed_components(table: np.ndarray, level: float = LEVEL) -> CrossedComponents:
    """Decompose ``table[d, s]`` (draw ``d``, seed ``s``; every draw run on the same seeds).

    The model is ``y = mu + a_d + b_s + e``, all three random (two-way ANOVA without
    replication). The interval of ``mu`` that generalises over both draws and seeds has the
    variance ``(MS_d + MS_s - MS_e) / (D S)`` with Satterthwaite's degrees of freedom; a
    Student-t interval over one draw's seeds leaves the draw term out. Needs ``D, S >= 2``.
    """
    y = np.asarray(table, dtype=np.float64)
    n_d, n_s = y.shape
    if n_d < 2 or n_s < 2:
        raise ValueError(f"needs at least 2 draws and 2 seeds, got {y.shape}")
    mean = float(y.mean())
    draw_means, seed_means = y.mean(axis=1), y.mean(axis=0)
    df_d, df_s, df_e = n_d - 1, n_s - 1, (n_d - 1) * (n_s - 1)
    ms_d = n_s * float(((draw_means - mean) ** 2).sum()) / df_d
    ms_s = n_d * float(((seed_means - mean) ** 2).sum()) / df_s
    residual = y - draw_means[:, None] - seed_means[None, :] + mean
    ms_e = float((residual ** 2).sum()) / df_e
    seed_sd = float(np.sqrt(y.var(axis=1, ddof=1).mean()))
    draw_sd = float(np.sqrt(max(0.0, (ms_d - ms_e) / n_s)))
    draw_p = float(_stats.f.sf(ms_d / ms_e, df_d, df_e)) if ms_e > 0 else float("nan")
    # a component estimated below zero counts as zero: its mean square then drops out
    # (with both kept, MS_d + MS_s - MS_e; with one, its MS; with none, MS_e)
    kept = [(ms, df) for ms, df in ((ms_d, df_d), (ms_s, df_s)) if ms > ms_e]
    if len(kept) == 2:
        combined, terms = ms_d + ms_s - ms_e, [*kept, (ms_e, df_e)]
    else:
        terms = kept or [(ms_e, df_e)]
        combined = terms[0][0]
    denominator = sum(ms ** 2 / df for ms, df in terms)
    df = combined ** 2 / denominator if denominator > 0 else float("inf")
    half = float(_stats.t.ppf(0.5 + level / 2, max(df, 1.0)) * np.sqrt(combined / (n_d * n_s)))
    return CrossedComponents(mean, draw_sd, seed_sd, draw_p, mean - half, mean + half, df)


def prediction_interval(values: Sequence[float] | np.ndarray, level: float = LEVEL
                        ) -> tuple[float, float]:
    """The Student-t prediction interval of *one new* value from the population of ``values``
    (e.g. one new training draw of a layer from its measured draws): ``(centre, half-width)``,
    ``mean ± t(level, n−1) · sd · sqrt(1 + 1/n)`` over the finite values.

    ``(nan, nan)`` for fewer than two finite values; half-width 0 when they are all equal.
    """
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    n = len(values)
    if n < 2:
        return float("nan"), float("nan")
    half = float(_stats.t.ppf(0.5 + level / 2, n - 1) * values.std(ddof=1)
                 * np.sqrt(1 + 1 / n))
    return float(values.mean()), half


__all__ = ["LEVEL", "CrossedComponents", "crossed_components", "difference_half_width",
           "prediction_interval", "t_interval"]


def rank_correlation(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray,
                     level: float = LEVEL) -> tuple[float, float, float]:
    """Spearman's rank correlation of paired values (NaN pairs dropped) and its interval:
    Fisher's z with the variance ``(1 + rho^2 / 2) / (n - 3)`` of Bonett & Wright (2000).

    ``(rho, low, high)``; all NaN for fewer than 4 pairs or a constant variable.
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    if len(x) < 4 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan"), float("nan"), float("nan")
    rho = float(_stats.spearmanr(x, y).statistic)
    z, half = np.arctanh(np.clip(rho, -0.999999, 0.999999)), float(
        _stats.norm.ppf(0.5 + level / 2) * np.sqrt((1 + rho**2 / 2) / (len(x) - 3)))
    return rho, float(np.tanh(z - half)), float(np.tanh(z + half))


def slope_interval(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray,
                   level: float = LEVEL) -> tuple[float, float, float, float]:
    """Least-squares slope of ``y`` on ``x`` (NaN pairs dropped), its t interval (n - 2 degrees
    of freedom) and the fit's R²: ``(slope, low, high, r2)``; all NaN for fewer than 3 pairs
    or a constant ``x``."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    if len(x) < 3 or np.ptp(x) == 0:
        return (float("nan"),) * 4
    fit = _stats.linregress(x, y)
    half = float(_stats.t.ppf(0.5 + level / 2, len(x) - 2) * fit.stderr)
    return float(fit.slope), float(fit.slope - half), float(fit.slope + half), \
        float(fit.rvalue**2)
