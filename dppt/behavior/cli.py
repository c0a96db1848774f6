"""``dppt train-behavior``: train (or load) a behaviour VAE, evaluate it, write results."""

from __future__ import annotations

import argparse
from pathlib import Path

from dppt.behavior.blind import BEHAVIOURS
from dppt.behavior.model import PROFILES


def train_and_report(behavior: str, profile: str, out: Path, progress: bool = True) -> dict:
    """Train/load, evaluate, write ``<out>/<behavior>.json`` and the two figures."""
    from dppt.behavior.evaluate import evaluate_behavior
    from dppt.behavior.figures import reconstruction_figure, traversal_figure
    from dppt.behavior.model import load_behavior
    from dppt.checkpoint import read_metadata
    from dppt.io import git_commit, machine, write_json

    model, info = load_behavior(behavior, profile, progress=progress)
    metrics = evaluate_behavior(model, info["dataset"])
    prior_outcomes = metrics.pop("_prior_outcomes")
    metrics.pop("_prior_actions")
    history = info["history"]
    train_seconds = (history["train_seconds"] if history
                     else read_metadata(info["checkpoint"])["extra"].get("train_seconds"))
    metrics.update({
        "dataset_seconds": info["dataset"].seconds,
        "train_seconds": train_seconds,
        "samples_per_second": history["samples_per_second"] if history else None,
        "kl_weight": info["config"].kl_weight, "epochs": info["config"].epochs,
        "final_recon_loss": history["recon"][-1] if history else None,
        "final_kl": history["kl"][-1] if history else None,
        "checkpoint": info["checkpoint"].name, "profile": profile,
        "git_commit": git_commit(), "machine": machine()})
    out.mkdir(parents=True, exist_ok=True)
    reconstruction_figure(model, info["dataset"], out / f"{behavior}_reconstructions.png")
    traversal_figure(model, behavior, out / f"{behavior}_traversal.png",
                     prior_outcomes=prior_outcomes)
    write_json(out / f"{behavior}.json", metrics)
    return metrics


def register(sub: argparse._SubParsersAction) -> None:
    """``dppt train-behavior --behavior grasp|throw|all [--profile ...] [--out DIR]``."""

    def run(args: argparse.Namespace) -> int:
        names = BEHAVIOURS if args.behavior == "all" else (args.behavior,)
        for name in names:
            m = train_and_report(name, args.profile, Path(args.out))
            print(f"{name}: recon tool error {m['recon_tool_error_cm_median']:.2f} cm (median), "
                  f"prior valid {m['prior_valid_fraction']:.3f}, coverage "
                  f"{m['coverage_cm_median']:.2f} / {m['coverage_cm_p90']:.2f} cm (median/p90), "
                  f"active units {m['active_units']}")
        return 0

    cmd = sub.add_parser("train-behavior", help="train and evaluate a behaviour VAE")
    cmd.add_argument("--behavior", choices=(*BEHAVIOURS, "all"), required=True)
    cmd.add_argument("--profile", choices=PROFILES, default="paper")
    cmd.add_argument("--out", default="results/behavior")
    cmd.set_defaults(func=run)
