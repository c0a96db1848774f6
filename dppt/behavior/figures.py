"""Figures of a behaviour model: reconstructions against originals, latent traversals."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dppt.behavior.dataset import TrajectoryDataset, outcomes_of
from dppt.behavior.evaluate import task_region
from dppt.behavior.vae import TrajectoryVAE, decode, reconstruct
from dppt.io import atomic_write
from dppt.sim import arm


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    atomic_write(path, lambda p: fig.savefig(p, dpi=90, format="png"))
    plt.close(fig)
    return path


def reconstruction_figure(model: TrajectoryVAE, dataset: TrajectoryDataset, path: Path,
                          n: int = 3) -> Path:
    """Joint-velocity curves of ``n`` held-out trajectories (solid) and reconstructions (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, held = dataset.split()
    u = dataset.trajectories[held[:n]].astype(np.float64)
    r = reconstruct(model, u)
    t = np.arange(arm.T) * arm.DT_COMMAND
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3), sharey=True)
    colors = plt.cm.tab10(np.arange(arm.N_JOINTS))
    for i, ax in enumerate(np.atleast_1d(axes)):
        for j in range(arm.N_JOINTS):
            ax.plot(t, u[i, :, j], color=colors[j], lw=1.5, label=arm.JOINTS[j])
            ax.plot(t, r[i, :, j], color=colors[j], lw=1.2, ls="--")
        ax.set_xlabel("time (s)")
        ax.set_title(f"held-out #{held[i]}", fontsize=9)
    np.atleast_1d(axes)[0].set_ylabel("joint velocity (rad/s)")
    np.atleast_1d(axes)[-1].legend(fontsize=6, loc="upper right")
    fig.suptitle(f"{dataset.behavior} VAE: original (solid) vs reconstruction (dashed)",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def traversal_figure(model: TrajectoryVAE, behavior: str, path: Path, span: float = 2.0,
                     steps: int = 9, prior_outcomes: np.ndarray | None = None) -> Path:
    """End points of decoded trajectories as each latent dimension sweeps [-span, span]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = model.config.latent_dim
    values = np.linspace(-span, span, steps)
    a = np.zeros((k * steps, k))
    for d in range(k):
        a[d * steps:(d + 1) * steps, d] = values
    ends = outcomes_of(behavior, np.clip(decode(model, a), -arm.VMAX, arm.VMAX))
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    if prior_outcomes is not None:
        ax.scatter(prior_outcomes[:, 0], prior_outcomes[:, 1], s=2, c="0.8",
                   label="prior samples")
    x0, x1, y0, y1 = task_region(behavior)
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="k",
                               label="task region"))
    for d in range(k):
        e = ends[d * steps:(d + 1) * steps]
        ax.plot(e[:, 0], e[:, 1], "-o", ms=3, label=f"a[{d}] from -{span} to +{span}")
        ax.annotate("+", e[-1, :2], fontsize=9)
    what = "tool end point" if behavior == "grasp" else "ball landing point"
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{behavior} VAE latent traversal: {what}", fontsize=10)
    ax.set_aspect("equal")
    ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    return _save(fig, path)
