"""Statistics shared by every experiment: percentile-bootstrap intervals of a mean.

The paper reports single runs without intervals; the reproduction runs several trials or seeds
per cell and reports the mean over them with a percentile-bootstrap 95 % interval (resampling
the per-trial or per-seed means, 10 000 resamples, seeded by the cell's name so a table is
identical run to run).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

N_BOOTSTRAP = 10_000


def bootstrap_ci(values: Sequence[float] | np.ndarray, rng: np.random.Generator,
                 n_boot: int = N_BOOTSTRAP, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one per trial or seed)."""
    values = np.asarray(values, dtype=np.float64)
    means = values[rng.integers(0, len(values), (n_boot, len(values)))].mean(axis=1)
    alpha = (1.0 - level) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def cell_rng(seed: int, names: Sequence[str]) -> np.random.Generator:
    """The bootstrap generator of one table cell: seeded by the run's seed and the cell's names."""
    return np.random.default_rng([int(seed), zlib.crc32("/".join(names).encode())])


__all__ = ["N_BOOTSTRAP", "bootstrap_ci", "cell_rng"]
