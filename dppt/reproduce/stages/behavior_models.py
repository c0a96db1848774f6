"""The behaviour stage (notebook ``behavior_models``): one trial per behaviour, each training
(or loading) its VAE and measuring it (:mod:`dppt.behavior.results`; docs/behavior.md).
"""

from __future__ import annotations

from dataclasses import replace

import pandas as pd

from dppt.behavior.model import behavior_model
from dppt.behavior.results import BehaviorTrial, behavior_trial
from dppt.reproduce.stages.base import (
    Stage,
    StageOutput,
    base_provenance,
    sweep_files,
    trial_code,
)
from dppt.reproduce.stages.models import vae_key
from dppt.reproduce.sweep import Trial


class BehaviorStage(Stage):
    name, title, notebook = "behavior", "Behaviour super-layer (trajectory VAEs)", \
        "behavior_models"
    modules = ("dppt.behavior.results",)
    metrics = ("recon_tool_error_cm_median", "recon_tool_error_cm_p90", "prior_valid_fraction",
               "coverage_cm_median", "coverage_cm_p90", "dataset_coverage_cm_median",
               "zero_latent_offset_cm", "prior_in_region_fraction",
               "zero_latent_offset_cm_robot", "prior_in_region_fraction_robot",
               "prior_hit_or_close_fraction", "prior_hit_fraction", "active_units",
               "n_trajectories", "epochs", "train_seconds")

    def plan(self, protocol) -> list[Trial]:
        code = trial_code("dppt.behavior.results")
        return [Trial(self.name, behavior_trial, BehaviorTrial(behavior_model(b, protocol)),
                      code=code) for b in protocol.behaviors]

    def dependencies(self, trials):
        checkpoints = {t.config.model.behavior: vae_key(t.config.model) for t in trials}
        return ([replace(t, deps={"vae": checkpoints[t.config.model.behavior]})
                 for t in trials], {"checkpoints": checkpoints})

    # no train_models: each trial trains (or loads) its own VAE, so with --jobs the behaviours
    # train in parallel (one torch thread each, the same networks as serially)

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        records = [r["record"] for r in sweep.results]
        summary = pd.DataFrame([{"behavior": r["behavior"],
                                 **{m: r.get(m) for m in self.metrics}} for r in records])
        provenance = base_provenance(self, protocol, sweep) | extra
        return StageOutput(self.name, {"summary": summary}, provenance, sweep_files(sweep),
                           protocol=protocol)
