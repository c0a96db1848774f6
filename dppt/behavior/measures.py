"""Measures of a behaviour model that may predict policy search in its latent space, from the
model and its dataset alone, never from policy scores (docs/behavior-study.md, *Measures*).

The pure functions take arrays and have known answers (``tests/test_behavior_study.py``):

- :func:`precision_recall`: improved precision and recall of generated against real samples
  (Kynkäänniemi et al., NeurIPS 2019): a sample is covered by the other set's k-NN manifold,
  the union of balls around each of its points with radius the distance to its k-th nearest
  neighbour in its own set.
- :func:`dci_disentanglement`: the disentanglement score of Eastwood & Williams (ICLR 2018) with
  a linear importance matrix: absolute standardised regression weights of each factor on the
  codes; per code 1 - the entropy (base: number of factors) of its importance over the factors,
  weighted by the code's share of all importance.
- :func:`local_linearity`: per anchor, the adjusted R² of a linear least-squares fit of a map
  on latent neighbours within a radius, and the fitted Jacobian.

:func:`measure_model` applies them to a model: its decoded prior samples against held-out
dataset trajectories, in trajectory space (per-joint scaled, flattened) and in outcome space
(the reach task's final tool x-y in ``sim``, cm), and the latent-to-outcome map around prior
anchors. :func:`measure` is the cached trial: one :class:`MeasureConfig`'s measures.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from dppt.behavior.dataset import TrajectoryDataset, outcomes_of
from dppt.behavior.evaluate import coverage_cm, start_posture, within_limits
from dppt.behavior.model import BehaviorModel, load_behavior
from dppt.behavior.vae import decode, reconstruct
from dppt.seeding import STUDY_MEASURES_STREAM
from dppt.sim import arm
from dppt.sim.tasks import make_task
from dppt.sim.tasks.reach import Reach
from dppt.threads import torch_threads


def _sq_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances ``[len(a), len(b)]`` (float64, clamped at 0)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2.0 * a @ b.T
    return np.maximum(d, 0.0)


def knn_radii(x: np.ndarray, k: int) -> np.ndarray:
    """Per point of ``x [n, D]``: the distance to its k-th nearest other point of ``x``."""
    if not 1 <= k < len(x):
        raise ValueError(f"k must be between 1 and len(x) - 1 = {len(x) - 1}, got {k}")
    d = _sq_distances(x, x)
    np.fill_diagonal(d, np.inf)
    return np.sqrt(np.partition(d, k - 1, axis=1)[:, k - 1])


def precision_recall(real: np.ndarray, fake: np.ndarray, k: int = 3) -> tuple[float, float]:
    """Improved (precision, recall) of samples ``fake [m, D]`` against ``real [n, D]``.

    Precision: the share of fake samples inside the real set's k-NN manifold; recall: the share
    of real samples inside the fake set's. Identical sets give (1, 1); a fake set collapsed onto
    one point gives recall near 0.
    """
    real_r, fake_r = knn_radii(real, k), knn_radii(fake, k)
    d = np.sqrt(_sq_distances(fake, real))  # [m, n]
    precision = float((d <= real_r[None] * (1 + 1e-9)).any(axis=1).mean())
    recall = float((d <= fake_r[:, None] * (1 + 1e-9)).any(axis=0).mean())
    return precision, recall


def dci_disentanglement(codes: np.ndarray, factors: np.ndarray) -> float:
    """DCI disentanglement of ``codes [n, d]`` with respect to ``factors [n, K]`` (K >= 2), with
    the linear importance ``|W|`` of the standardised least-squares fit ``factors ≈ codes W``.
    Codes of zero variance carry no importance. 1: each code informs one factor; 0: every
    informative code informs all factors equally. NaN if no code carries importance."""
    c, f = np.asarray(codes, dtype=np.float64), np.asarray(factors, dtype=np.float64)
    if c.ndim != 2 or f.ndim != 2 or len(c) != len(f) or f.shape[1] < 2:
        raise ValueError(f"codes [n, d] and factors [n, K >= 2] with the same n, got {c.shape} "
                         f"and {f.shape}")
    c_std, f_std = c.std(0), f.std(0)
    live = c_std > 1e-12 * max(1.0, float(np.abs(c).max()))
    if not live.any():
        return float("nan")
    cz = (c[:, live] - c[:, live].mean(0)) / c_std[live]
    fz = (f - f.mean(0)) / np.where(f_std > 0, f_std, 1.0)
    weights = np.linalg.lstsq(cz, fz, rcond=None)[0]  # [d_live, K]
    importance = np.abs(weights)
    total = importance.sum()
    if total <= 0:
        return float("nan")
    p = importance / np.maximum(importance.sum(1, keepdims=True), 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        entropy = -np.where(p > 0, p * np.log(p), 0.0).sum(1) / np.log(f.shape[1])
    return float(((importance.sum(1) / total) * (1.0 - entropy)).sum())


def local_linearity(fn: Callable[[np.ndarray], np.ndarray], anchors: np.ndarray,
                    directions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """How linear ``fn`` (latents ``[B, d]`` -> outputs ``[B, D]``) is around each anchor.

    ``anchors [M, d]``; ``directions [M, n, d]`` (n > d + 1): the neighbours of anchor m are
    ``anchors[m] + radius * directions[m]``. Per anchor, least squares of every output on
    ``[1, directions]``; returns (adjusted R² pooled over the outputs ``[M]``, NaN where the
    outputs do not vary; Jacobians ``[M, D, d]`` in output units per latent unit).
    """
    M, n, d = directions.shape
    if n <= d + 1:
        raise ValueError(f"need more neighbours than latent dimensions + 1 ({d + 1}), got {n}")
    points = anchors[:, None, :] + radius * directions
    y = np.asarray(fn(points.reshape(M * n, d)), dtype=np.float64).reshape(M, n, -1)
    r2, jac = np.empty(M), np.empty((M, y.shape[2], d))
    for m in range(M):
        x = np.column_stack([np.ones(n), directions[m]])
        coef, *_ = np.linalg.lstsq(x, y[m], rcond=None)
        residual = ((y[m] - x @ coef) ** 2).sum()
        total = ((y[m] - y[m].mean(0)) ** 2).sum()
        r2[m] = np.nan if total <= 0 else 1 - (residual / total) * (n - 1) / (n - d - 1)
        jac[m] = coef[1:].T / radius
    return r2, jac


def measure_model(model: Any, dataset: TrajectoryDataset, *, n_measure: int = 1000,
                  k_nearest: int = 3, n_anchors: int = 50, n_neighbours: int = 24,
                  neighbourhood: float = 0.5, seed: int = 0) -> dict[str, Any]:
    """The measures of a grasp behaviour model (a VAE or the PCA baseline; docs/behavior-study.md).

    Real samples: the first ``n_measure`` held-out trajectories of ``dataset`` and their
    recorded outcomes; generated: ``n_measure`` decoded prior samples ``a ~ N(0, I)``, executed
    (clipped to the velocity limits) on the reach task in ``sim``. Returns the measures by name
    (floats, and ``active_units`` an int).
    """
    if dataset.behavior != "grasp":
        raise ValueError(f"the study's measures are for the grasp behaviour, got "
                         f"{dataset.behavior!r}")
    d = model.config.latent_dim
    rng = np.random.default_rng([seed, STUDY_MEASURES_STREAM])
    train, held = dataset.split()
    real = dataset.trajectories[held[:n_measure]].astype(np.float64)
    real_out = dataset.outcomes[held[:n_measure]].astype(np.float64)
    joint_std = np.maximum(dataset.trajectories[train].std(axis=(0, 1), ddof=1), 1e-3)

    def flat(u: np.ndarray) -> np.ndarray:  # trajectory space: per-joint scaled, 140 values
        return (np.asarray(u) / joint_std).reshape(len(u), -1)

    with make_task("reach", "sim") as task:
        def outcome(u: np.ndarray) -> np.ndarray:  # final tool position [n, 3], m
            return outcomes_of("grasp", np.clip(u, -arm.VMAX, arm.VMAX), task)

        recon_out = outcome(reconstruct(model, real))
        prior = decode(model, rng.standard_normal((n_measure, d)))
        prior_out = outcome(prior)
        zero_out = outcome(decode(model, np.zeros((1, d))))
        anchors = rng.standard_normal((n_anchors, d))
        directions = rng.standard_normal((n_anchors, n_neighbours, d))
        lin_traj, _ = local_linearity(lambda a: flat(decode(model, a)), anchors, directions,
                                      neighbourhood)
        lin_out, jac = local_linearity(lambda a: 100 * outcome(decode(model, a))[:, :2],
                                       anchors, directions, neighbourhood)
    with torch.no_grad():
        codes = model.encode(torch.as_tensor(real, dtype=torch.float32))[0].double().numpy()
    p_traj, r_traj = precision_recall(flat(real), flat(prior), k_nearest)
    p_out, r_out = precision_recall(100 * real_out[:, :2], 100 * prior_out[:, :2], k_nearest)
    x0, x1, y0, y1 = Reach.region
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    spread = 100 * prior_out[:, :2] - 100 * prior_out[:, :2].mean(0)
    return {
        "recon_tool_error_cm_median": float(np.median(
            100 * np.linalg.norm(recon_out - real_out, axis=1))),
        "prior_valid_fraction": float(within_limits(prior, start_posture("grasp")).mean()),
        "coverage_cm_median": float(np.median(coverage_cm(prior_out[:, :2], Reach.region,
                                                          seed=seed))),
        "precision_trajectory": p_traj, "recall_trajectory": r_traj,
        "precision_outcome": p_out, "recall_outcome": r_out,
        "active_units": int((codes.var(0) > 0.01).sum()),
        "disentanglement": dci_disentanglement(codes, real_out),
        "local_linearity_trajectory": float(np.nanmean(lin_traj)),
        "local_linearity_outcome": float(np.nanmean(lin_out)),
        "outcome_scale_cm": float(np.mean(np.linalg.norm(jac, axis=(1, 2)))),
        "prior_spread_cm": float(np.sqrt((spread ** 2).sum(1).mean())),
        "zero_offset_cm": float(100 * np.linalg.norm(zero_out[0, :2] - centre)),
    }


@dataclass(frozen=True)
class MeasureConfig:
    """One model's measures: its name, its spec, and the sizes of :func:`measure_model`."""

    name: str
    model: BehaviorModel
    n_measure: int = 1000
    k_nearest: int = 3
    n_anchors: int = 50
    n_neighbours: int = 24
    neighbourhood: float = 0.5
    seed: int = 0


def measure(config: MeasureConfig) -> dict[str, Any]:
    """``{"model": name, <measure>: value}`` of one model (loaded, or trained on first use),
    a pure function of its config; torch on one thread."""
    c = config
    with torch_threads(1):
        model, info = load_behavior(c.model, progress=False)
        values = measure_model(model, info["dataset"], n_measure=c.n_measure,
                               k_nearest=c.k_nearest, n_anchors=c.n_anchors,
                               n_neighbours=c.n_neighbours, neighbourhood=c.neighbourhood,
                               seed=c.seed)
    return {"model": c.name, **values}


__all__ = ["MeasureConfig", "dci_disentanglement", "knn_radii", "local_linearity", "measure",
           "measure_model", "precision_recall"]
