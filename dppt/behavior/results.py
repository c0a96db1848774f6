"""One behaviour trial: train (or load) a VAE, evaluate it for policy search, draw its figures.

:func:`train_and_report` writes ``<behavior>.json`` (the metrics of
:func:`dppt.behavior.evaluate.evaluate_behavior` with training figures and provenance),
``<behavior>_reconstructions.png`` and ``<behavior>_traversal.png`` under ``out``; the
reproduction's behaviour stage runs it once per behaviour (:func:`behavior_trial`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dppt.behavior.evaluate import evaluate_behavior
from dppt.behavior.figures import reconstruction_figure, traversal_figure
from dppt.behavior.model import BehaviorModel, load_behavior
from dppt.checkpoint import read_metadata
from dppt.io import bundle_files, git_commit, machine, progress_enabled, write_json


def train_and_report(spec: BehaviorModel, out: Path, progress: bool = True) -> dict[str, Any]:
    """Train/load, evaluate, write ``<out>/<behavior>.json`` and the two figures."""
    model, info = load_behavior(spec, progress=progress)
    behavior = spec.behavior
    metrics = evaluate_behavior(model, info["dataset"])
    prior_outcomes = metrics.pop("_prior_outcomes")
    metrics.pop("_prior_actions")
    history = info["history"] or read_metadata(info["checkpoint"])["extra"].get("history")
    train_seconds = (history["train_seconds"] if history
                     else read_metadata(info["checkpoint"])["extra"].get("train_seconds"))
    metrics.update({
        "dataset_seconds": info["dataset"].seconds,
        "train_seconds": train_seconds,
        "samples_per_second": history["samples_per_second"] if history else None,
        "kl_weight": spec.vae.kl_weight, "epochs": spec.vae.epochs,
        "latent_dim": spec.vae.latent_dim,
        "final_recon_loss": history["recon"][-1] if history else None,
        "final_kl": history["kl"][-1] if history else None,
        "precision": spec.vae.precision, "device": spec.vae.device,
        # the convergence curves (docs/design.md §5): per epoch, training loss terms and the
        # held-out reconstruction loss of the encoder means (scaled units)
        "train_recon_per_epoch": [round(v, 5) for v in history["recon"]] if history else None,
        "held_out_recon_per_epoch": ([round(v, 5) for v in history["held_out_recon"]]
                                     if history and "held_out_recon" in history else None),
        "checkpoint": info["checkpoint"].name,
        "git_commit": git_commit(), "machine": machine()})
    out.mkdir(parents=True, exist_ok=True)
    reconstruction_figure(model, info["dataset"], out / f"{behavior}_reconstructions.png")
    traversal_figure(model, behavior, out / f"{behavior}_traversal.png",
                     prior_outcomes=prior_outcomes)
    write_json(out / f"{behavior}.json", metrics)
    return metrics


@dataclass(frozen=True)
class BehaviorTrial:
    """One behaviour trial of the stage: the model to train, evaluate and draw."""

    model: BehaviorModel


def behavior_trial(trial: BehaviorTrial) -> dict[str, Any]:
    """:func:`train_and_report` into a temporary folder: its record and its files' bytes."""
    return bundle_files(train_and_report, spec=trial.model, progress=progress_enabled())


def summary_line(record: dict[str, Any]) -> str:
    """One printed line of a behaviour's results."""
    return (f"{record['behavior']}: recon tool error {record['recon_tool_error_cm_median']:.2f} "
            f"cm (median), prior valid {record['prior_valid_fraction']:.3f}, coverage "
            f"{record['coverage_cm_median']:.2f} / {record['coverage_cm_p90']:.2f} cm "
            f"(median/p90), active units {record['active_units']}")


__all__ = ["BehaviorTrial", "behavior_trial", "summary_line", "train_and_report"]
