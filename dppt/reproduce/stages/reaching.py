"""The reaching stage (notebook ``reaching``): the protocol's policy-search trials and Table I's
reference rows, assembled into Table I and Fig. 6 (:mod:`dppt.experiments.reaching`;
docs/reaching.md).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pandas as pd

from dppt.analysis.tables import markdown, table1_beside_paper
from dppt.behavior.model import load_behavior
from dppt.experiments import figures, reaching
from dppt.experiments.reaching import VARIANTS
from dppt.io import library_versions
from dppt.reproduce.stages.base import (
    Stage,
    StageOutput,
    base_provenance,
    text_writer,
    trial_code,
)
from dppt.reproduce.stages.models import vae_file, vae_key
from dppt.reproduce.sweep import Trial
from dppt.sim.tasks.reach import REWARD_TYPES


class ReachingStage(Stage):
    """Reaching: the protocol's trials plus its reference rows, assembled into Table I."""

    name, title, notebook = "reaching", "Simulated reaching: Fig. 6 and Table I", "reaching"
    modules = ("dppt.experiments.reaching",)

    def plan(self, protocol) -> list[Trial]:
        configs = reaching.plan(protocol)
        if any(c.variant == "sb3_contrib" for c in configs) and (
                reason := reaching.peers_missing()):
            configs = [c for c in configs if c.variant != "sb3_contrib"]
            if not configs:
                raise ValueError(f"nothing to run: variants=['sb3_contrib'] but {reason}")
            warnings.warn(f"skipping the sb3_contrib peer rows: {reason}", RuntimeWarning,
                          stacklevel=2)
        first = configs[0]
        refs = reaching.ReferencesConfig(first.seed, protocol.trials, first.n_targets,
                                         first.behavior, protocol.ceiling_samples)
        module = "dppt.experiments.reaching"
        return ([Trial(self.name, reaching.run_trial, c,
                       code=(trial_code(module, peers=True) if c.variant == "sb3_contrib"
                             else trial_code(module, c.algorithm)))
                 for c in configs] +
                [Trial(self.name, reaching.run_references, refs, code=trial_code(module))])

    def dependencies(self, trials):
        key = vae_key(trials[0].config.behavior)
        return ([replace(t, deps={"vae": key}) for t in trials],
                {"behavior": {"behavior": "grasp", "checkpoint": key}})

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        load_behavior(trials[0].config.behavior, progress=progress)
        return {}

    def model_files(self, trials):
        return [{"vae": vae_file(t.deps["vae"])} for t in trials]

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        *results, refs = sweep.results
        configs = [t.config for t in sweep.trials[:-1]]
        keys = ["algorithm", "variant", "reward_type", "trial"]
        curves = reaching.ordered(pd.concat([r.curves for r in results], ignore_index=True),
                                  [*keys, "iteration"])
        evaluation = reaching.ordered(
            pd.concat([r.evaluation for r in results], ignore_index=True),
            [*keys, "targets", "eval_reward"])
        first, ref_config = configs[0], sweep.trials[-1].config
        table = reaching.table1(evaluation)
        missing = "sb3_contrib" in protocol.variants and reaching.peers_missing()
        seconds: dict[str, float] = {}
        for config, s in zip(configs, sweep.seconds, strict=False):
            name = f"{config.algorithm}/{config.variant}"
            seconds[name] = round(seconds.get(name, 0.0) + s, 3)
        provenance = {
            "experiment": "reaching (paper Sec. IV-B, Fig. 6, Table I)",
            **base_provenance(self, protocol, sweep),
            "sizes": {"trials": ref_config.trials, "n_iterations": first.n_iterations,
                      "n_episodes": first.n_episodes, "n_targets": first.n_targets},
            "algorithms": sorted({c.algorithm for c in configs}, key=reaching.ALGORITHMS.index),
            "variants": sorted({c.variant for c in configs}, key=reaching.VARIANTS.index),
            "reward_types": sorted({c.reward_type for c in configs}, key=REWARD_TYPES.index),
            "seed": first.seed,
            "skipped": {"sb3_contrib": missing} if missing else {},
            "trial_seeds": {t: reaching.trial_seed(first.seed, t)
                            for t in range(ref_config.trials)},
            **extra,
            "duration_seconds": round(sweep.wall_seconds, 3),
            "trial_seconds": seconds,
            "versions": library_versions(),
            "paper_table1": reaching.PAPER_TABLE1,
            "ceiling_samples": ref_config.n_samples,
        }
        targets = reaching.targets_frame(first.seed, ref_config.trials, first.n_targets)
        return StageOutput(self.name, {"curves": curves, "evaluation": evaluation,
                                       "table1": table, "references": refs,
                                       "targets": targets}, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        curves, text = output.tables["curves"], table1_text(output.tables)
        files = {"table1.md": text_writer(text)}
        variants = set(curves.variant)
        if "faithful" in variants:  # the paper's figure
            files[figures.REACHING_CURVES_PNG] = lambda p: figures.fig6_reaching_curves(
                curves, p, ("faithful",))
        if variants != {"faithful"}:
            files[figures.REACHING_CURVES_ALL_PNG] = lambda p: figures.fig6_reaching_curves(
                curves, p, VARIANTS)
        return files


def table1_text(tables: dict[str, pd.DataFrame]) -> str:
    """``table1.md``: Table I beside the paper's values (the README's view), with its caption."""
    n = sorted(tables["table1"].n_trials.unique().tolist())
    return ("Table I: the deterministic policy (mean action) after training, mean reward over "
            f"the targets, mean [t 95 % interval] over {n} trials; each policy scored with the "
            "reward it was trained with. References: the initial policy g_b(0) on every target, "
            "and the decoder's ceiling (the best prior sample per target).\n\n"
            + markdown(table1_beside_paper(tables["table1"], tables["references"])))
