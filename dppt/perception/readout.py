"""Evaluation read-outs of the perception features (paper Fig. 8, docs/design.md §6).

How well do the 16 numbers ``f_p`` locate the object? A linear map with a bias from the features
to the object's 2-D table position is fit by (lightly ridge-regularised) least squares on one set
of images and its error, in cm, is measured on another. Linear on purpose: the policy layers
see the features directly, so information that needs a deep decoder to extract does not count.

Also: feature points drawn on the input image, as in the paper's Fig. 8.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def _numpy(values: Any) -> np.ndarray:
    """A numpy view of an array-like or a (possibly grad-requiring) torch tensor."""
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


def _as_2d(name: str, values: Any, width: int | None = None) -> np.ndarray:
    arr = _numpy(values).astype(np.float64)
    if arr.ndim != 2 or (width is not None and arr.shape[1] != width):
        want = f"[N, {width}]" if width is not None else "[N, D]"
        raise ValueError(f"{name} must be {want}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains non-finite values")
    return arr


@dataclass(frozen=True)
class LinearReadout:
    """``position = features @ weight + bias``; positions in metres."""

    weight: np.ndarray  # [D, 2]
    bias: np.ndarray  # [2]

    def predict(self, features: Any) -> np.ndarray:
        """Table positions ``[N, 2]`` (m) for features ``[N, D]``."""
        return _as_2d("features", features, self.weight.shape[0]) @ self.weight + self.bias

    def errors_cm(self, features: Any, positions: Any) -> np.ndarray:
        """Euclidean position error per image, in cm."""
        truth = _as_2d("positions", positions, 2)
        pred = self.predict(features)
        if len(pred) != len(truth):
            raise ValueError(f"features and positions differ in length: {len(pred)} vs "
                             f"{len(truth)}")
        return 100.0 * np.linalg.norm(pred - truth, axis=1)


def fit_readout(features: Any, positions: Any, ridge: float = 1e-4) -> LinearReadout:
    """Least squares with a bias from ``features [N, D]`` to ``positions [N, 2]`` (m).

    ``ridge`` is added to the diagonal of the (per-sample averaged) normal equations for the
    weights only, not the bias: the features live in [-1, 1], so a fixed small value keeps
    near-collinear feature points (two filters on one object) from blowing up the weights.
    """
    x = _as_2d("features", features)
    y = _as_2d("positions", positions, 2)
    if len(x) != len(y):
        raise ValueError(f"features and positions differ in length: {len(x)} vs {len(y)}")
    if len(x) < 2:
        raise ValueError(f"need at least 2 samples to fit a read-out, got {len(x)}")
    if ridge < 0:
        raise ValueError(f"ridge must be >= 0, got {ridge}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    gram = xc.T @ xc / len(x) + ridge * np.eye(x.shape[1])
    weight = np.linalg.lstsq(gram, xc.T @ yc / len(x), rcond=None)[0]
    return LinearReadout(weight=weight, bias=my - mx @ weight)


def readout_error_cm(fit_features: Any, fit_positions: Any, eval_features: Any,
                     eval_positions: Any, ridge: float = 1e-4) -> np.ndarray:
    """Fit a read-out on one set, return per-image errors (cm) on another."""
    return fit_readout(fit_features, fit_positions, ridge).errors_cm(eval_features,
                                                                      eval_positions)


def feature_pixels(features: Any, extent: tuple[float, float] = (0.0, 199.0)) -> np.ndarray:
    """Feature coordinates ``[..., 2K]`` in [-1, 1] → pixel ``(column, row)`` ``[..., K, 2]``.

    ``extent`` is the pixel centre that -1 and +1 map to; for a model use
    ``model.config.pixel_extent`` (the receptive-field centres of its last map), the default maps
    [-1, 1] onto the full 200-pixel image.
    """
    arr = _numpy(features).astype(np.float64)
    if arr.shape[-1] % 2:
        raise ValueError(f"features must have an even last dimension (x, y pairs), "
                         f"got shape {arr.shape}")
    lo, hi = extent
    return lo + (arr.reshape(*arr.shape[:-1], -1, 2) + 1.0) / 2.0 * (hi - lo)


def display_image(image: Any) -> np.ndarray:
    """An image for ``imshow``: ``[3, H, W]`` or ``[H, W, 3]``, uint8 or float, → HWC in [0, 1].

    Mean-centred float images are rescaled by their own min/max.
    """
    arr = _numpy(image)
    if arr.ndim == 3 and arr.shape[0] in (1, 3) and arr.shape[-1] not in (1, 3):
        arr = np.moveaxis(arr, 0, -1)
    if arr.dtype == np.uint8:
        return arr.astype(np.float64) / 255.0
    arr = arr.astype(np.float64)
    if arr.min() < 0.0 or arr.max() > 1.0:
        arr = (arr - arr.min()) / max(arr.max() - arr.min(), 1e-12)
    return arr


def draw_feature_points(ax: Axes, image: Any, features: Any,
                        extent: tuple[float, float] = (0.0, 199.0), title: str | None = None,
                        marker_size: float = 40.0) -> None:
    """Show ``image`` on a matplotlib axis with its ``K`` feature points, one colour each."""
    import matplotlib.pyplot as plt

    points = feature_pixels(features, extent).reshape(-1, 2)
    colours = plt.get_cmap("tab10")(np.arange(len(points)) % 10)
    ax.imshow(display_image(image))
    ax.scatter(points[:, 0], points[:, 1], s=marker_size, c=colours,
               marker="o", edgecolors="white", linewidths=0.8)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)


def feature_points_figure(images: Sequence[Any], features: Sequence[Any],
                          extent: tuple[float, float] = (0.0, 199.0),
                          titles: Sequence[str] | None = None, ncols: int = 4) -> Figure:
    """A grid of images with their feature points (paper Fig. 8); returns the Figure."""
    import matplotlib.pyplot as plt

    if len(images) != len(features) or len(images) == 0:
        raise ValueError(f"need equally many (>0) images and feature vectors, got {len(images)} "
                         f"and {len(features)}")
    ncols = min(ncols, len(images))
    nrows = -(-len(images) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.6 * ncols, 2.6 * nrows), squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i < len(images):
            draw_feature_points(ax, images[i], features[i], extent,
                                titles[i] if titles is not None else None)
        else:
            ax.set_axis_off()
    fig.tight_layout()
    return fig
