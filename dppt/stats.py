"""Statistics shared by every experiment: Student-t intervals of a mean (docs/design.md §11).

The paper reports single runs without intervals. The reproduction runs several trials or seeds
per cell and reports the mean over them with a 95 % Student-t interval: ``mean ± t(n-1) · s/√n``
over the per-trial or per-seed means (``s`` with ``ddof=1``). A difference between two cells
paired by seed (common random numbers) is the same interval over the per-seed differences.
Two intervals from independent runs are compared by :func:`difference_half_width`.
"""

from __future__ import annotations

from collections.abc import Sequence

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


__all__ = ["LEVEL", "difference_half_width", "t_interval"]
