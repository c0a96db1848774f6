"""One perception trial: train (or load) ``f_p`` of a variant, evaluate it, draw its figures
(docs/design.md §6).

:func:`train_perception` ``(variant, protocol, out)`` builds (or loads) the variant's training
set (``paper``: known distractors; ``robust``: plus the procedural pool), trains (or loads) the
spatial autoencoder with a held-out convergence point after every epoch, evaluates it on real
renders (:mod:`dppt.perception.evaluate`) and writes under ``out``: ``<variant>.json`` (the
evaluation's metrics, read-out errors in cm; reconstruction losses, timings, restarts,
convergence curves, the acceptance ``bars`` ``NONE_BAR_CM``, ``KNOWN_RATIO_BAR``,
``TRAIN_BAR_S``, configs and provenance; also returned),
``fig8_feature_points_<variant>.png`` (the paper's Fig. 8),
``<variant>_benchmark_failures.png``, ``<variant>_dataset.png`` (Fig. 4) and
``<variant>_convergence.png``. Checkpoints and datasets stay in the cache, never in ``out``.
:func:`perception_trial` is the stage's trial (the record and the files' bytes).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dppt.io import atomic_write, bundle_files, git_commit, machine, progress_enabled, write_json
from dppt.perception.benchmark import FAMILY as BENCHMARK
from dppt.perception.dataset import PerceptionDataset, build_dataset
from dppt.perception.evaluate import (
    EvalConfig,
    EvalSet,
    evaluate,
    failure_figure,
    feature_figure,
    render_eval_set,
)
from dppt.perception.model import perception_model, train_or_load
from dppt.protocols import PerceptionProtocol

NONE_BAR_CM = 2.0  #: median ``none`` read-out error at most this
KNOWN_RATIO_BAR = 1.25  #: ``known`` at most this times ``none``
TRAIN_BAR_S = 20 * 60  #: paper-size training at most 20 min on the 2-core machine


def dataset_figure(data: PerceptionDataset, path: str | Path, n: int = 4) -> Path:
    """Training inputs (composites, before noise) above their clean 60×60 targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = np.linspace(0, len(data) - 1, n).round().astype(int)
    fig, axes = plt.subplots(2, n, figsize=(2.2 * n, 4.4), squeeze=False)
    for k, i in enumerate(picks):
        axes[0, k].imshow(data.images[i])
        axes[0, k].set_title(f"input #{i} ({data.n_distractors[i]} distr.)", fontsize=8)
        axes[1, k].imshow(data.targets[i], cmap="gray", vmin=0, vmax=1)
        axes[1, k].set_title("target (clean, 60x60)", fontsize=8)
    for ax in axes.flat:
        ax.set_axis_off()
    fig.suptitle(f"perception training set: {data.config.variant}", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    atomic_write(path, lambda p: fig.savefig(p, dpi=64, format="png"))
    plt.close(fig)
    return path


def _rounded(values: Any, digits: int = 4) -> Any:
    if isinstance(values, dict):
        return {k: _rounded(v, digits) for k, v in values.items()}
    if isinstance(values, list):
        return [_rounded(v, digits) for v in values]
    if isinstance(values, float):
        return round(values, digits)
    return values


CONVERGENCE_KEYS = ("held_out_median_cm_none", "held_out_median_cm_known",
                    "held_out_median_cm_unknown", "held_out_p90_cm_none", "held_out_recon_none")


def convergence_point(eval_set: EvalSet) -> Callable[[int, Any], dict[str, float]]:
    """The per-epoch held-out figures (the convergence curves that fix the epoch count,
    docs/design.md §6): read-out median per condition and p90 without distractors, both
    regions pooled, and the reconstruction loss without distractors."""
    def point(epoch: int, model: Any) -> dict[str, float]:
        m = evaluate(model, eval_set)
        return {**{f"held_out_median_cm_{c}": round(m["position_error_cm"][c], 4)
                   for c in ("none", "known", "unknown")},
                "held_out_p90_cm_none": round(m["position_error_p90_cm"]["none"], 4),
                "held_out_recon_none": round(m["recon_loss"]["none"], 6)}
    return point


def convergence_figure(record: dict[str, Any], path: str | Path) -> Path:
    """Held-out read-out error and reconstruction loss against training epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = record["convergence"]
    epochs = np.arange(1, len(curves["held_out_median_cm_none"]) + 1)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(8.4, 3.0))
    for c in ("none", "known", "unknown"):
        ax.plot(epochs, curves[f"held_out_median_cm_{c}"], marker=".", label=f"median, {c}")
    ax.plot(epochs, curves["held_out_p90_cm_none"], ls="--", label="p90, none")
    ax.set(xlabel="epoch", ylabel="held-out read-out error (cm)", yscale="log",
           title=f"{record['variant']}: read-out error")
    ax.legend(fontsize=7)
    bx.plot(epochs, curves["held_out_recon_none"], marker=".")
    bx.set(xlabel="epoch", ylabel="held-out reconstruction MSE", yscale="log",
           title="reconstruction (no distractors)")
    fig.tight_layout()
    atomic_write(Path(path), lambda p: fig.savefig(p, dpi=90, format="png"))
    plt.close(fig)
    return Path(path)


def eval_config(protocol: PerceptionProtocol) -> EvalConfig:
    """The evaluation renders of a protocol (shared by its variants)."""
    return EvalConfig(n_fit=protocol.n_fit, n_eval=protocol.n_eval, seed=protocol.seed)


def train_perception(variant: str, protocol: PerceptionProtocol, out: str | Path,
                     progress: bool = True, eval_set: EvalSet | None = None,
                     use_cache: bool = True) -> dict[str, Any]:
    """Build, train, evaluate one variant under a protocol; write its JSON and figures.

    ``eval_set`` lets several variants share one set of evaluation renders (it must have been
    rendered with this protocol's sizes and seed). Returns the JSON record.
    """
    data_config, train_config = perception_model(variant, protocol)
    out = Path(out)
    load_start = os.getloadavg()
    evaluation = eval_config(protocol)
    if eval_set is not None and eval_set.config != evaluation:
        raise ValueError(f"eval_set was rendered with {eval_set.config}, the protocol needs "
                         f"{evaluation}")
    data = build_dataset(data_config, progress, use_cache)
    eval_set = eval_set or render_eval_set(evaluation, progress)
    model, history, train_cached = train_or_load(data, train_config, progress, use_cache,
                                                 on_epoch=convergence_point(eval_set))
    load_after_train = os.getloadavg()
    start = time.perf_counter()
    metrics = evaluate(model, eval_set)
    eval_seconds = eval_set.seconds + time.perf_counter() - start
    errors = metrics.pop("errors_cm")
    none, known = metrics["position_error_cm"]["none"], metrics["position_error_cm"]["known"]
    bench = metrics["distractors"][BENCHMARK]
    record: dict[str, Any] = {
        "variant": variant,
        "profile": protocol.profile,
        "seed": protocol.seed,
        "git_commit": git_commit(),
        **metrics,
        "recon_loss": {"train": history["recon_loss"][-1], **metrics["recon_loss"]},
        "dataset_seconds": data.seconds,
        "dataset_cached": data.cached,
        "train_seconds": history["seconds"],
        "train_cached": train_cached,
        "eval_seconds": eval_seconds,
        "train_images_per_second": history["images_per_second"],
        "temperature": history["temperature"],
        "restarts": history.get("restarts", 0),
        "missed_object_cm": history.get("missed_object_cm", []),
        "n_train_images": len(data),
        "train_recon_loss_per_epoch": history["recon_loss"],
        "train_smoothness_per_epoch": history["smoothness"],
        "convergence": {k: history.get(k, []) for k in CONVERGENCE_KEYS},
        "bars": {"none_le_2cm": none <= NONE_BAR_CM,
                 "known_le_1.25_none": known <= KNOWN_RATIO_BAR * none,
                 "train_le_20min": history["seconds"] <= TRAIN_BAR_S,
                 **({"benchmark_share_over_3cm_le_0.05": bench["share_over_3cm"] <= 0.05,
                     "benchmark_p90_le_3cm": bench["p90_cm"] <= 3.0,
                     "none_le_1cm": none <= 1.0} if variant == "robust" else {})},
        "load_average": {"start": load_start, "after_train": load_after_train,
                         "end": os.getloadavg()},
        "machine": machine(),
        "dataset_config": dataclasses.asdict(data_config),
        "dataset_hash": data.content_hash,
        "train_config": dataclasses.asdict(train_config),
        "eval_config": dataclasses.asdict(evaluation),
        "errors_cm": {c: [round(e, 3) for e in v] for c, v in errors.items()},
    }
    record = _rounded(record)
    feature_figure(model, eval_set, out / f"fig8_feature_points_{variant}.png",
                   title=f"{variant} dataset: feature points (known: top, unknown: bottom)")
    failure_figure(model, eval_set, errors[BENCHMARK], out / f"{variant}_benchmark_failures.png",
                   title=f"{variant}: held-out benchmark, largest read-out errors first")
    dataset_figure(data, out / f"{variant}_dataset.png")
    convergence_figure(record, out / f"{variant}_convergence.png")
    write_json(out / f"{variant}.json", record)
    return record


@dataclass(frozen=True)
class PerceptionTrial:
    """One perception trial of the stage: a variant under a protocol."""

    variant: str
    protocol: PerceptionProtocol


def perception_trial(trial: PerceptionTrial) -> dict[str, Any]:
    """:func:`train_perception` into a temporary folder: its record and its files' bytes."""
    return bundle_files(train_perception, variant=trial.variant, protocol=trial.protocol,
                        progress=progress_enabled())


def summary_line(record: dict[str, Any]) -> str:
    """One printed line of a variant's results."""
    e = record["position_error_cm"]
    return (f"{record['variant']:<8} read-out error (median cm) none {e['none']:.2f}, known "
            f"{e['known']:.2f}, unknown {e['unknown']:.2f}; recon "
            f"{record['recon_loss']['none']:.4f}; train {record['train_seconds']:.0f} s")


__all__ = ["PerceptionTrial", "dataset_figure", "eval_config", "perception_trial",
           "summary_line", "train_perception"]
