"""The perception stage (notebook ``perception``): one trial per training-set variant, each
training (or loading) its spatial autoencoder and measuring it, with the held-out distractor
benchmark (:mod:`dppt.perception.results`; docs/perception.md).
"""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd

from dppt.perception.results import PerceptionTrial, perception_trial
from dppt.reproduce.stages.base import (
    Stage,
    StageOutput,
    base_provenance,
    sweep_files,
    trial_code,
)
from dppt.reproduce.stages.models import perception_dependency
from dppt.reproduce.sweep import Trial


class PerceptionStage(Stage):
    name, title, notebook = "perception", "Perception super-layer (spatial autoencoder)", \
        "perception"
    modules = ("dppt.perception.results",)
    conditions = ("none", "known", "unknown", "benchmark")
    serial = True

    def plan(self, protocol) -> list[Trial]:
        code = trial_code("dppt.perception.results")
        return [Trial(self.name, perception_trial, PerceptionTrial(v, protocol), code=code)
                for v in protocol.variants]

    def dependencies(self, trials):
        deps = {t.config.variant: perception_dependency(t.config.variant, t.config.protocol)
                for t in trials}
        return ([replace(t, deps=deps[t.config.variant]) for t in trials],
                {"dependencies": deps})

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        rows = []
        for result in sweep.results:
            r = result["record"]
            errors, p90 = r.get("position_error_cm", {}), r.get("position_error_p90_cm", {})
            rows.append({"variant": r["variant"],
                         **{f"error_cm_{c}": errors.get(c) for c in self.conditions},
                         **{f"error_cm_p90_{c}": p90.get(c) for c in self.conditions},
                         **{f"share_over_3cm_{c}": r.get("distractors", {}).get(c, {}).get(
                             "share_over_3cm") for c in self.conditions},
                         "recon_loss_none": r.get("recon_loss", {}).get("none"),
                         "n_train_images": r.get("n_train_images"),
                         "precision": r.get("train_config", {}).get("precision"),
                         "dataset_seconds": r.get("dataset_seconds"),
                         "train_seconds": r.get("train_seconds")})
        provenance = base_provenance(self, protocol, sweep) | extra
        # the held-out distractor benchmark, {variant: {condition: {median_cm, p90_cm,
        # share_over_3cm}}} (conditions include benchmark:<colour bin>)
        bench = {r["record"]["variant"]: r["record"]["distractors"] for r in sweep.results
                 if "distractors" in r["record"]}
        files = sweep_files(sweep) | {
            "benchmark.json": (json.dumps(bench, indent=2) + "\n").encode()}
        return StageOutput(self.name, {"summary": pd.DataFrame(rows).dropna(axis=1, how="all")},
                           provenance, files, protocol=protocol)
