"""``dppt train-perception``: dataset → spatial autoencoder → evaluation → results (issue 6).

For each variant (``paper``: the paper's known-distractor dataset; ``robust``: plus the procedural
family, :mod:`dppt.perception.dataset`) this builds (or loads from the cache) the training set,
trains the spatial autoencoder (or loads the cached checkpoint trained with the same config on
the same data), evaluates it on real renders (:mod:`dppt.perception.evaluate`) and writes, under
``--out`` (default ``results/perception``):

* ``<variant>.json`` — metrics with provenance: ``position_error_cm`` (median read-out error per
  condition ``none``/``known``/``unknown``), ``recon_loss``, ``dataset_seconds``,
  ``train_seconds``, ``variant``, ``profile``, ``git_commit`` and more (p90 errors, per-task
  errors, temperature, images/s, machine load, configs, cache flags, the issue's bars);
* ``<variant>_features.png`` — Fig. 7: feature points on renders with known and unknown
  distractors;
* ``<variant>_dataset.png`` — a few training inputs beside their clean targets (Fig. 4).

Checkpoints and datasets stay in the cache (``dppt.io.cache_dir()``), never in ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from dppt.checkpoint import read_metadata
from dppt.io import atomic_write, cache_dir, config_hash, git_commit, machine, write_json
from dppt.perception.checkpoints import load_spatial_autoencoder, save_spatial_autoencoder
from dppt.perception.dataset import (
    VARIANTS,
    DatasetConfig,
    PerceptionDataset,
    build_dataset,
    dataset_path,
)
from dppt.perception.evaluate import EvalConfig, EvalSet, evaluate, feature_figure, render_eval_set
from dppt.perception.profiles import PROFILES, get_profile
from dppt.perception.spatial_autoencoder import SpatialAutoencoder, SpatialAutoencoderConfig
from dppt.perception.train import PerceptionTrainConfig, train_spatial_autoencoder

DEFAULT_OUT = "results/perception"
#: The network (``dppt.perception.spatial_autoencoder``) with its softmax temperature starting at
#: 0.05 instead of 0.1. Measured at the quick size (read-out error, none/known/unknown, cm): on
#: one dataset draw 0.1 learnt nothing (8.1 / 9.0 / 9.0, features parked on static table edges)
#: while 0.05 gave 0.56 / 0.53 / 0.67; on other draws both learnt. A sharper softmax makes each
#: point follow its filter's strongest response from the start, and the yellow object is one.
MODEL = SpatialAutoencoderConfig(initial_temperature=0.05)
NONE_BAR_CM = 2.0  #: issue 6: median ``none`` error at most this
KNOWN_RATIO_BAR = 1.25  #: issue 6: ``known`` at most this times ``none``
TRAIN_BAR_S = 20 * 60  #: issue 6: paper-size training at most 20 min on the 2-core machine


def checkpoint_stem(data: PerceptionDataset, config: PerceptionTrainConfig) -> Path:
    """Cache location of the model trained with ``config`` on ``data`` (config + data hash)."""
    key = config_hash(config, data.content_hash)
    return cache_dir() / "perception" / f"sae-{data.config.variant}-{key}"


def configs(variant: str, profile: str, seed: int = 0
            ) -> tuple[DatasetConfig, PerceptionTrainConfig]:
    """The training set's and the training's configs of a variant at a profile.

    The one place they are made, so ``dppt train-perception``, the robot tasks and the
    reproduction's cache keys always name the same model.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    prof = get_profile(profile)
    return (DatasetConfig(variant=variant, n_base=prof.n_base, n_variants=prof.n_variants,
                          seed=seed),
            PerceptionTrainConfig(model=MODEL, epochs=prof.epochs, seed=seed))


def load_trained(variant: str, profile: str, seed: int = 0,
                 progress: bool = False) -> SpatialAutoencoder:
    """The trained spatial autoencoder of a variant (``f_p``, eval mode, frozen use).

    A cached model is found from the dataset file's metadata alone, without loading its
    images; otherwise the dataset is built (or loaded) and the model trained and cached.
    """
    data_config, train_config = configs(variant, profile, seed)
    path = dataset_path(data_config)
    if path.exists():
        with np.load(path) as npz:
            content_hash = json.loads(str(npz["meta"]))["content_hash"]
        stem = checkpoint_stem(SimpleNamespace(config=data_config, content_hash=content_hash),
                               train_config)
        if stem.with_suffix(".pt").exists():
            return load_spatial_autoencoder(stem, train_config.model, content_hash)
    model, _, _ = train_or_load(build_dataset(data_config, progress), train_config, progress)
    return model


def train_or_load(data: PerceptionDataset, config: PerceptionTrainConfig,
                  progress: bool = True, use_cache: bool = True
                  ) -> tuple[SpatialAutoencoder, dict[str, Any], bool]:
    """The model trained on ``data`` with ``config``: from the cache, or trained and cached.

    Returns ``(model in eval mode, training history, whether it came from the cache)``.
    """
    stem = checkpoint_stem(data, config)
    if use_cache and stem.with_suffix(".pt").exists():
        model = load_spatial_autoencoder(stem, config.model, data.content_hash)
        return model, read_metadata(stem)["extra"]["history"], True
    model, history = train_spatial_autoencoder(data.inputs(progress), data.target_tensor(),
                                               data.sequence_ids, config, progress)
    if use_cache:
        save_spatial_autoencoder(stem, model, data_hash=data.content_hash,
                                 extra={"history": history, "train_config": config})
    return model, history, False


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


def train_perception(variant: str = "paper", profile: str = "quick",
                     out: str | Path = DEFAULT_OUT, seed: int = 0, progress: bool = True,
                     eval_set: EvalSet | None = None, use_cache: bool = True) -> dict[str, Any]:
    """Build, train, evaluate one variant at one profile; write its JSON and figures.

    ``eval_set`` lets several variants share one set of evaluation renders (it must have been
    rendered with this profile's sizes and seed). Returns the JSON record.
    """
    data_config, train_config = configs(variant, profile, seed)
    prof = get_profile(profile)
    out = Path(out)
    load_start = os.getloadavg()
    eval_config = EvalConfig(n_fit=prof.n_fit, n_eval=prof.n_eval, seed=seed)
    if eval_set is not None and eval_set.config != eval_config:
        raise ValueError(f"eval_set was rendered with {eval_set.config}, profile {profile!r} "
                         f"needs {eval_config}")
    data = build_dataset(data_config, progress, use_cache)
    model, history, train_cached = train_or_load(data, train_config, progress, use_cache)
    load_after_train = os.getloadavg()
    eval_set = eval_set or render_eval_set(eval_config, progress)
    start = time.perf_counter()
    metrics = evaluate(model, eval_set)
    eval_seconds = eval_set.seconds + time.perf_counter() - start
    errors = metrics.pop("errors_cm")
    none, known = metrics["position_error_cm"]["none"], metrics["position_error_cm"]["known"]
    record: dict[str, Any] = {
        "variant": variant,
        "profile": profile,
        "seed": seed,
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
        "n_train_images": len(data),
        "train_recon_loss_per_epoch": history["recon_loss"],
        "train_smoothness_per_epoch": history["smoothness"],
        "bars": {"none_le_2cm": none <= NONE_BAR_CM,
                 "known_le_1.25_none": known <= KNOWN_RATIO_BAR * none,
                 "train_le_20min": history["seconds"] <= TRAIN_BAR_S},
        "load_average": {"start": load_start, "after_train": load_after_train,
                         "end": os.getloadavg()},
        "machine": machine(),
        "dataset_config": dataclasses.asdict(data_config),
        "dataset_hash": data.content_hash,
        "train_config": dataclasses.asdict(train_config),
        "eval_config": dataclasses.asdict(eval_config),
        "errors_cm": {c: [round(e, 3) for e in v] for c, v in errors.items()},
    }
    record = _rounded(record)
    feature_figure(model, eval_set, out / f"{variant}_features.png",
                   title=f"{variant} dataset: feature points (known: top, unknown: bottom)")
    dataset_figure(data, out / f"{variant}_dataset.png")
    write_json(out / f"{variant}.json", record)
    return record


def _print_summary(records: list[dict[str, Any]]) -> None:
    print(f"{'variant':<8} {'none':>6} {'known':>6} {'unknown':>8}  (median cm)  recon  "
          "dataset_s  train_s")
    for r in records:
        e = r["position_error_cm"]
        print(f"{r['variant']:<8} {e['none']:6.2f} {e['known']:6.2f} {e['unknown']:8.2f}  "
              f"{'':11}  {r['recon_loss']['none']:.4f} {r['dataset_seconds']:9.0f} "
              f"{r['train_seconds']:8.0f}")


def register(sub: argparse._SubParsersAction) -> None:
    """``dppt train-perception [--profile tiny|quick|paper] [--variant paper|robust|all]``."""

    def run(args: argparse.Namespace) -> int:
        variants = VARIANTS if args.variant == "all" else (args.variant,)
        prof = get_profile(args.profile)
        eval_set = render_eval_set(EvalConfig(n_fit=prof.n_fit, n_eval=prof.n_eval,
                                              seed=args.seed), progress=True)
        records = [train_perception(v, args.profile, args.out, args.seed, True, eval_set)
                   for v in variants]
        for v in variants:
            print(f"wrote {Path(args.out) / (v + '.json')}")
        _print_summary(records)
        return 0

    cmd = sub.add_parser("train-perception",
                         help="build the perception dataset, train and evaluate the spatial "
                              "autoencoder (issue 6)")
    cmd.add_argument("--profile", choices=tuple(PROFILES), default="quick")
    cmd.add_argument("--variant", choices=(*VARIANTS, "all"), default="all")
    cmd.add_argument("--out", default=DEFAULT_OUT)
    cmd.add_argument("--seed", type=int, default=0)
    cmd.set_defaults(func=run)
