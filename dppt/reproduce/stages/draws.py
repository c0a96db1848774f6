"""The model-draw stage (notebook ``draws``): each training draw's layer trials and Table II's
headline runs on each draw (:mod:`dppt.experiments.draws`; docs/draws.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from dppt.behavior.model import behavior_model
from dppt.behavior.results import BehaviorTrial, behavior_trial
from dppt.experiments import draws, figures, robot_tasks
from dppt.experiments.robot_tasks import RunConfig
from dppt.perception.results import PerceptionTrial, perception_trial
from dppt.reproduce.stages.base import StageOutput, base_provenance, text_writer, trial_code
from dppt.reproduce.stages.models import perception_dependency, vae_key
from dppt.reproduce.stages.robot_tasks import RobotTasksStage, observed_duration
from dppt.reproduce.sweep import Trial
from dppt.sim.tasks import TASKS


class DrawsStage(RobotTasksStage):
    """The model-draw study (:mod:`dppt.experiments.draws`): each training draw's layer trials
    (the behaviour and perception stages' own trials for draw 0) and Table II's headline runs
    on each draw (draw 0's are the robot-task stage's own runs, so their cache is shared)."""

    name, title, notebook = "draws", "How far do Table II's cells move with the layers' draws?", \
        "draws"
    modules = ("dppt.experiments.draws", "dppt.perception.model")

    def plan(self, protocol) -> list[Trial]:
        behaviours = list(dict.fromkeys(TASKS[t].behaviour for t in protocol.tasks))
        layers = []
        for draw in range(protocol.draws):
            behavior, perception = draws.layer_protocols(protocol, draw)
            layers += [Trial("behavior" if draw == 0 else self.name, behavior_trial,
                             BehaviorTrial(behavior_model(b, behavior)),
                             code=trial_code("dppt.behavior.results")) for b in behaviours]
            layers.append(Trial("perception" if draw == 0 else self.name, perception_trial,
                                PerceptionTrial("paper", perception),
                                code=trial_code("dppt.perception.results")))
        runs = [Trial("robot_tasks" if draws.draw_of(c) == 0 else self.name, robot_tasks.run,
                      c, code=trial_code("dppt.experiments.robot_tasks", c.policy_search))
                for c in draws.run_configs(protocol)]
        return layers + runs

    def train_models(self, trials, jobs=1, backend="loky", ray_address=None, progress=False):
        return super().train_models([t for t in trials if is_run(t)], jobs, backend,
                                    ray_address, progress)

    def dependencies(self, trials):
        vaes: dict[Any, str] = {}
        perception: dict[tuple[str, Any], dict[str, str]] = {}

        def vae(spec: Any) -> str:
            if spec not in vaes:
                vaes[spec] = vae_key(spec)
            return vaes[spec]

        def sae(variant: str, profile: Any) -> dict[str, str]:
            if (variant, profile) not in perception:
                perception[variant, profile] = perception_dependency(variant, profile)
            return perception[variant, profile]

        ready = []
        for t in trials:
            c = t.config
            if is_run(t):
                deps = {"vae": vae(c.behavior_model),
                        "perception": sae(c.perception_variant, c.perception_profile)}
            elif hasattr(c, "model"):  # a behaviour trial
                deps = {"vae": vae(c.model)}
            else:  # a perception trial
                deps = sae(c.variant, c.protocol)
            ready.append(replace(t, deps=deps))
        return ready, {}

    def precompute(self, trials, jobs, backend, ray_address=None, progress=False):
        return super().precompute([t for t in trials if is_run(t)], jobs, backend,
                                  ray_address, progress)

    def model_files(self, trials):
        runs = iter(super().model_files([t for t in trials if is_run(t)]))
        return [next(runs) if is_run(t) else {} for t in trials]

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        runs = [r for r in sweep.results if isinstance(r, robot_tasks.RunResult)]
        records = [{**result["record"], "draw": draws.draw_of(trial.config)}
                   for trial, result in zip(sweep.trials, sweep.results, strict=True)
                   if not is_run(trial)]
        table = draws.runs_table(runs)
        tables = {"runs": table, "per_draw": draws.per_draw(table),
                  "spread": draws.spread(table), "layers": draws.layers_table(records)}
        provenance = {"experiment": "model draws (beyond the paper)",
                      **base_provenance(self, protocol, sweep), **extra,
                      "duration_seconds": observed_duration(sweep, extra)}
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        tables, files = output.tables, {}
        if len(tables["spread"]):
            files[figures.DRAWS_PNG] = lambda p: figures.draws_figure(tables["runs"],
                                                                      tables["spread"], p)
        return {**files, "reading.md": text_writer(draws.reading(tables["spread"],
                                                                    tables["layers"]))}


def is_run(trial: Trial) -> bool:
    """Whether a trial is a robot run (not a layer trial of the draws stage)."""
    return isinstance(trial.config, RunConfig)
