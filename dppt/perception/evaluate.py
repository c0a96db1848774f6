"""Evaluating ``f_p`` on real renders of the ``robot`` world (docs/design.md §6, *Evaluation*).

:func:`render_eval_set` renders scenes built by ``Task.make_scene`` (not composites) with the
object at fresh positions in both task regions (``grasp`` with the arm tucked, ``throw`` with
the arm raised holding the ball): ``n_fit`` fit images per region without distractors
(scene seeds from ``READOUT_FIT_SEED0``) and ``n_eval`` held-out images per region and
condition (``CONDITIONS``: none, known, unknown, benchmark; seeds from ``READOUT_HELD_SEED0``,
shared by the conditions, so their errors are paired; :mod:`dppt.seeding`).

:func:`evaluate` fits one linear read-out per region from the 16 features to the object's
table (x, y) (:mod:`dppt.perception.readout`) and returns the held-out errors in cm (median and
p90 pooled over regions, per region, per benchmark colour bin; also a single read-out over both
regions and its geometric reference ``pixel_readout_cm``) and the reconstruction loss against
the clean target per condition. :func:`feature_figure` and :func:`failure_figure` draw Fig. 8.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from dppt.io import atomic_write
from dppt.perception import benchmark
from dppt.perception.frames import REGION_TASKS, target_image
from dppt.perception.objects import COLOUR_BINS
from dppt.perception.readout import feature_points_figure, fit_readout
from dppt.perception.spatial_autoencoder import SpatialAutoencoder, encode_images
from dppt.seeding import READOUT_FIT_SEED0, READOUT_HELD_SEED0, READOUT_SEED_STRIDE
from dppt.sim.camera import crop_resize
from dppt.sim.tasks import DISTRACTOR_FAMILIES, Scene, Task, make_task

#: ("none", "known", "unknown", "benchmark"): the task's distractor families and the held-out
#: benchmark (:mod:`dppt.perception.benchmark`)
CONDITIONS = (*DISTRACTOR_FAMILIES, benchmark.FAMILY)


@dataclass(frozen=True)
class EvalConfig:
    """Sizes of the evaluation: images per task region (both regions are evaluated)."""

    n_fit: int = 150  #: ``none`` images per region to fit the read-out
    n_eval: int = 100  #: held-out images per region and condition
    n_figure: int = 2  #: images per region and distractor condition in the Fig. 8 figure
    ridge: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_fit < 3:
            raise ValueError(f"n_fit must be >= 3 (a 2-D linear read-out), got {self.n_fit}")
        if self.n_eval < 1:
            raise ValueError(f"n_eval must be >= 1, got {self.n_eval}")
        if not 0 <= self.n_figure <= self.n_eval:
            raise ValueError(f"n_figure must be in [0, n_eval={self.n_eval}], "
                             f"got {self.n_figure}")


@dataclass
class EvalImages:
    """Images of one (region, condition) set: inputs, truth and (held-out only) clean targets."""

    inputs: torch.Tensor  #: [n, 3, 200, 200] mean-centred, as Task.observe gives them
    positions: np.ndarray  #: [n, 2] object table position (m)
    pixels: np.ndarray  #: [n, 2] projected object centre (column, row)
    targets: torch.Tensor | None = None  #: [n, 60, 60] clean grayscale of the same scene
    display: list[np.ndarray] = field(default_factory=list)  #: first frames, for figures
    colour_bins: list[str] = field(default_factory=list)  #: benchmark: each scene's colour bin


@dataclass
class EvalSet:
    config: EvalConfig
    fit: dict[str, EvalImages]  #: per task
    held: dict[tuple[str, str], EvalImages]  #: per (task, condition)
    seconds: float


def _render(task: Task, seeds: range, scene_of: Callable[[Task, int], Scene], with_targets: bool,
            n_display: int, bar) -> EvalImages:
    inputs, positions, pixels, targets, display = [], [], [], [], []
    for k, seed in enumerate(seeds):
        scene = scene_of(task, seed)
        obs = task.observe(scene)
        inputs.append(torch.from_numpy(obs.image).permute(2, 0, 1))
        positions.append(obs.object_pos[:2])
        pixels.append(obs.object_pixel)
        if k < n_display:
            display.append(crop_resize(task.render(scene)))
        if with_targets:
            clean = task.make_scene(seed, "none")
            targets.append(torch.from_numpy(target_image(task.render(clean))))
        bar.update()
    return EvalImages(torch.stack(inputs), np.array(positions), np.array(pixels),
                      torch.stack(targets) if with_targets else None, display)


def render_eval_set(config: EvalConfig | None = None, progress: bool = True) -> EvalSet:
    """Render the evaluation images (independent of any model, so shareable by variants)."""
    config = config or EvalConfig()
    start = time.perf_counter()
    fit, held = {}, {}
    total = len(REGION_TASKS) * (config.n_fit + len(CONDITIONS) * config.n_eval)
    bar = tqdm(total=total, desc="perception eval renders", unit="img", disable=not progress)
    fit0 = READOUT_FIT_SEED0 + READOUT_SEED_STRIDE * config.seed
    held0 = READOUT_HELD_SEED0 + READOUT_SEED_STRIDE * config.seed
    seeds = range(held0, held0 + config.n_eval)
    for name in REGION_TASKS:
        task = make_task(name, "robot")
        try:
            fit[name] = _render(task, range(fit0, fit0 + config.n_fit),
                                lambda t, s: t.make_scene(s, "none"), False, 0, bar)
            for cond in DISTRACTOR_FAMILIES:
                held[name, cond] = _render(task, seeds,
                                           lambda t, s, c=cond: t.make_scene(s, c), True,
                                           config.n_figure if cond != "none" else 0, bar)
        finally:
            task.close()
        # every benchmark frame is kept for display: the failure figure picks among them
        with benchmark.benchmark_task(name) as task:
            images = _render(task, seeds, benchmark.benchmark_scene, True, config.n_eval, bar)
            images.colour_bins = [benchmark.colour_bin(s) for s in seeds]
            held[name, benchmark.FAMILY] = images
    bar.close()
    return EvalSet(config, fit, held, time.perf_counter() - start)


def _summary(errors: dict[str, np.ndarray], q: float) -> dict[str, float]:
    return {c: float(np.percentile(e, q)) for c, e in errors.items()}


@torch.no_grad()
def evaluate(model: SpatialAutoencoder, eval_set: EvalSet) -> dict[str, Any]:
    """Read-out errors (cm) and reconstruction losses of ``model`` on ``eval_set``.

    Returns a JSON-able dict: ``position_error_cm`` (median per condition, both regions pooled,
    one read-out per region), ``position_error_p90_cm``, ``position_error_mean_cm``,
    ``distractors`` (per condition and per benchmark colour bin ``benchmark:<bin>``:
    ``median_cm``, ``p90_cm``, ``share_over_3cm``),
    ``position_error_cm_by_task``, ``position_error_cm_single_readout`` (one read-out for both
    regions), ``pixel_readout_cm`` (the per-region read-out applied to the true object pixel:
    the perspective's share of the error), ``recon_loss`` (per condition) and image counts.
    """
    ridge = eval_set.config.ridge
    feats = {name: encode_images(model, eval_set.fit[name].inputs).numpy()
             for name in REGION_TASKS}
    held_feats = {key: encode_images(model, images.inputs).numpy()
                  for key, images in eval_set.held.items()}
    per_task: dict[str, dict[str, np.ndarray]] = {}
    pixel_ref: dict[str, float] = {}
    for name in REGION_TASKS:
        fit = eval_set.fit[name]
        readout = fit_readout(feats[name], fit.positions, ridge)
        per_task[name] = {c: readout.errors_cm(held_feats[name, c],
                                               eval_set.held[name, c].positions)
                          for c in CONDITIONS}
        pixel_fit = fit_readout(fit.pixels, fit.positions, 0.0)
        none = eval_set.held[name, "none"]
        pixel_ref[name] = float(np.median(pixel_fit.errors_cm(none.pixels, none.positions)))
    pooled = {c: np.concatenate([per_task[n][c] for n in REGION_TASKS]) for c in CONDITIONS}

    single = fit_readout(np.concatenate([feats[n] for n in REGION_TASKS]),
                         np.concatenate([eval_set.fit[n].positions for n in REGION_TASKS]), ridge)
    single_err = {c: np.concatenate([single.errors_cm(held_feats[n, c],
                                                      eval_set.held[n, c].positions)
                                     for n in REGION_TASKS]) for c in CONDITIONS}
    bins = np.concatenate([eval_set.held[n, benchmark.FAMILY].colour_bins
                           for n in REGION_TASKS])
    bench = pooled[benchmark.FAMILY]
    distractors = {c: benchmark.summary(e) for c, e in pooled.items()}
    distractors |= {f"{benchmark.FAMILY}:{b}": benchmark.summary(bench[bins == b])
                    for b in COLOUR_BINS if (bins == b).any()}
    recon = {}
    model.eval()
    device = next(model.parameters()).device
    for c in CONDITIONS:
        sq, count = 0.0, 0
        for n in REGION_TASKS:
            images = eval_set.held[n, c]
            for i in range(0, len(images.inputs), 128):
                out = model(images.inputs[i:i + 128].to(device))[1].cpu()
                sq += float(((out - images.targets[i:i + 128]) ** 2).sum())
                count += out.numel()
        recon[c] = sq / count
    return {
        "position_error_cm": _summary(pooled, 50),
        "position_error_p90_cm": _summary(pooled, 90),
        "position_error_mean_cm": {c: float(e.mean()) for c, e in pooled.items()},
        "distractors": distractors,
        "position_error_cm_by_task": {n: _summary(per_task[n], 50) for n in REGION_TASKS},
        "position_error_cm_single_readout": _summary(single_err, 50),
        "pixel_readout_cm": pixel_ref,
        "recon_loss": recon,
        "n_eval_images": {"fit_per_task": eval_set.config.n_fit,
                          "held_out_per_task_and_condition": eval_set.config.n_eval,
                          "tasks": list(REGION_TASKS)},
        "errors_cm": {c: e.tolist() for c, e in pooled.items()},
    }


def _save(fig, path: str | Path, title: str) -> Path:
    import matplotlib.pyplot as plt

    if title:
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
    path = Path(path)
    atomic_write(path, lambda p: fig.savefig(p, dpi=72, format="png"))
    plt.close(fig)
    return path


def region_readout(model: SpatialAutoencoder, eval_set: EvalSet, name: str):
    """The linear read-out of task region ``name``, fit on its ``none`` fit renders."""
    fit = eval_set.fit[name]
    return fit_readout(encode_images(model, fit.inputs).numpy(), fit.positions,
                       eval_set.config.ridge)


def feature_figure(model: SpatialAutoencoder, eval_set: EvalSet, path: str | Path,
                   title: str = "") -> Path:
    """Fig. 8: feature points on held-out renders with known (top) and unknown (bottom)
    distractors, both task regions; each panel's title gives its read-out error."""
    import matplotlib

    matplotlib.use("Agg")

    n_fig = eval_set.config.n_figure
    readouts = {name: region_readout(model, eval_set, name) for name in REGION_TASKS}
    images, features, titles = [], [], []
    for cond in ("known", "unknown"):
        for name in REGION_TASKS:
            readout = readouts[name]
            held = eval_set.held[name, cond]
            f = encode_images(model, held.inputs[:n_fig]).numpy()
            err = readout.errors_cm(f, held.positions[:n_fig])
            for k in range(n_fig):
                images.append(held.display[k])
                features.append(f[k])
                titles.append(f"{cond}, {name}: {err[k]:.1f} cm")
    fig = feature_points_figure(images, features, model.config.pixel_extent, titles,
                                ncols=max(1, len(images) // 2))
    return _save(fig, path, title)


def failure_figure(model: SpatialAutoencoder, eval_set: EvalSet, errors_cm: Sequence[float],
                   path: str | Path, title: str = "", n: int = 8) -> Path:
    """Fig. 8 on the benchmark: feature points on the ``n`` benchmark renders with the largest
    read-out errors, both regions, worst first; each panel gives its region, colour bin and
    error. The failures (errors above 3 cm) come first; where there are fewer than ``n``, the
    panels after them are the largest errors below 3 cm (the title says how many failed).

    ``errors_cm``: :func:`evaluate`'s benchmark errors (``errors_cm["benchmark"]``, regions in
    ``REGION_TASKS`` order), so only the drawn images are encoded again.
    """
    import matplotlib

    matplotlib.use("Agg")

    held = [(name, k) for name in REGION_TASKS
            for k in range(len(eval_set.held[name, benchmark.FAMILY].inputs))]
    if len(errors_cm) != len(held):
        raise ValueError(f"errors_cm has {len(errors_cm)} values for {len(held)} benchmark "
                         "images")
    errors = np.asarray(errors_cm, float)
    order = np.argsort(-errors, kind="stable")[:n]
    images, features, titles = [], [], []
    for i in order:
        name, k = held[i]
        shown = eval_set.held[name, benchmark.FAMILY]
        images.append(shown.display[k])
        features.append(encode_images(model, shown.inputs[k:k + 1]).numpy()[0])
        titles.append(f"{name}, {shown.colour_bins[k]}: {errors[i]:.1f} cm")
    fig = feature_points_figure(images, features, model.config.pixel_extent, titles,
                                ncols=min(4, len(images)))
    failed = int((errors > benchmark.THRESHOLD_CM).sum())
    summary = (f"{failed} of {len(errors)} benchmark errors above {benchmark.THRESHOLD_CM:g} "
               f"cm; the largest {len(images)}")
    return _save(fig, path, f"{title}\n{summary}" if title else summary)


__all__ = ["CONDITIONS", "EvalConfig", "EvalImages", "EvalSet", "evaluate", "failure_figure",
           "feature_figure", "render_eval_set"]
