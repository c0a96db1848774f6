"""The behaviour-model study's stage (notebook ``behavior_study``): a measure trial per model,
Table I's reaching trials in each model's latent space and the reaching factors
(:mod:`dppt.experiments.behavior_study`; docs/behavior-study.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from dppt.analysis.tables import markdown
from dppt.behavior.measures import measure
from dppt.experiments import behavior_study as study
from dppt.experiments import figures, reaching
from dppt.protocols import make_protocol
from dppt.reproduce.stages.base import (
    Stage,
    StageOutput,
    base_provenance,
    text_writer,
    trial_code,
)
from dppt.reproduce.stages.models import behavior_spec, train_vaes, vae_file, vae_key
from dppt.reproduce.sweep import Trial


class BehaviorStudyStage(Stage):
    """The behaviour-model study (:mod:`dppt.experiments.behavior_study`): a measure trial per
    model, Table I's reaching trials in each model's latent space and the reaching factors.
    A trial that is one of Table I's (today's VAE at the reference factors) is the reaching
    stage's own, so their cache is shared. The models that are not trained yet train in
    parallel before the trials (:meth:`train_models`), one torch thread each."""

    name, title, notebook = "behavior_study", \
        "What makes the behaviour layer good for policy search?", "behavior_study"
    modules = ("dppt.experiments.behavior_study",)

    def plan(self, protocol) -> list[Trial]:
        table1 = set(reaching.plan(make_protocol("reaching", protocol.profile)))
        module = "dppt.experiments.reaching"

        def reach(c: Any) -> Trial:
            return Trial("reaching" if c in table1 else self.name, reaching.run_trial, c,
                         code=trial_code(module, c.algorithm))

        code = trial_code("dppt.behavior.measures")
        return ([Trial(self.name, measure, c, code=code)
                 for c in study.measure_configs(protocol)]
                + [reach(c) for _, c in study.reach_configs(protocol)]
                + [reach(c) for c in study.factor_configs(protocol)])

    def dependencies(self, trials):
        keys: dict[Any, str] = {}
        ready = []
        for t in trials:
            spec = behavior_spec(t.config)
            if spec not in keys:
                keys[spec] = vae_key(spec)
            ready.append(replace(t, deps={"vae": keys[spec]}))
        return ready, {}

    def model_files(self, trials):
        """The VAE file each trial loads (none for the PCA baseline, fitted on load): the
        digests Table I's shared trials record, so the two stages' records agree."""
        return [{"vae": vae_file(t.deps["vae"])} if t.deps["vae"].startswith("vae-") else {}
                for t in trials]

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        """Train the VAEs that unfinished trials load and the cache lacks, ``jobs`` at a time
        (:func:`train_vaes`), before their digests are recorded with the trials."""
        specs = (behavior_spec(t.config) for t in trials if not t.path.exists())
        return {"models": train_vaes(self.name, specs, jobs, backend, ray_address, progress)}

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        n_models = len(study.measure_configs(protocol))
        names = [name for name, _ in study.reach_configs(protocol)]
        records = sweep.results[:n_models]
        reach = sweep.results[n_models:n_models + len(names)]
        factors = study.factors_table(sweep.results[n_models + len(names):])
        evaluation = study.evaluation_frame(list(zip(names, reach, strict=True)))
        scores = study.scores_table(evaluation)
        models = study.models_table(study.family(protocol), records, scores)
        tables = {"models": models, "scores": scores, "evaluation": evaluation,
                  "reaching_factors": factors, "factors_summary": study.factors_summary(factors),
                  "correlations": study.correlations(models, protocol.policy_searches)}
        provenance = {"experiment": "behaviour-model study (beyond the paper)",
                      **base_provenance(self, protocol, sweep), **extra,
                      "duration_seconds": round(sweep.wall_seconds + extra.get(
                          "models", {}).get("seconds", 0.0), 3),
                      "paper": {"table1_trpo_novel_continuous": study.PAPER_TRPO_NOVEL}}
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        t = output.tables
        files = {}
        if len(t["models"]) and study.score_column("trpo", "continuous") in t["models"]:
            files[figures.BEHAVIOR_STUDY_PNG] = lambda p: figures.behavior_study_figure(
                t["models"], t["correlations"], p)
        return {**files, "table.md": text_writer(markdown(study.family_table(t["models"]))),
                "reading.md": text_writer(study.reading(t["models"], t["correlations"],
                                                        t["factors_summary"]))}
