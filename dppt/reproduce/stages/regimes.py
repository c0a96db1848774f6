"""The regime-map stage (notebook ``regimes``): robot cells and reaching cells over placement,
budget, step size and training targets, loading their models as the robot tasks do
(:mod:`dppt.experiments.regimes`; docs/regimes.md).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from dppt.experiments import figures, reaching, regimes, robot_tasks
from dppt.reproduce.stages.base import StageOutput, base_provenance, text_writer, trial_code
from dppt.reproduce.stages.robot_tasks import RobotTasksStage, observed_duration
from dppt.reproduce.sweep import Trial


class RegimesStage(RobotTasksStage):
    """The regime map (:mod:`dppt.experiments.regimes`): robot cells and reaching cells (the
    models they load are trained as for the robot tasks)."""

    name, title, notebook = "regimes", "In which regime does the paper's claim hold?", "regimes"
    modules = ("dppt.experiments.regimes", "dppt.perception.model")

    def plan(self, protocol) -> list[Trial]:
        robot = regimes.robot_runs(protocol) if "robot" in protocol.parts else []
        reach = regimes.reaching_trials(protocol) if "reaching" in protocol.parts else []
        robot_code = trial_code("dppt.experiments.robot_tasks", "trpo")
        reach_code = trial_code("dppt.experiments.reaching", "trpo")
        return ([Trial(self.name, robot_tasks.run, c, code=robot_code) for c in robot] +
                [Trial(self.name, reaching.run_trial, c, code=reach_code) for c in reach])

    def assemble(self, sweep, protocol, extra) -> StageOutput:
        runs = [r for r in sweep.results if isinstance(r, robot_tasks.RunResult)]
        reach = [r for r in sweep.results if not isinstance(r, robot_tasks.RunResult)]
        tables: dict[str, pd.DataFrame] = {}
        if runs:
            tables["robot"] = regimes.robot_table(runs)
            tables["robot_curves"] = regimes.robot_curves(runs)
        if reach:
            tables["reaching"] = regimes.reaching_table(reach)
        provenance = {
            "experiment": "regime map (beyond the paper)",
            **base_provenance(self, protocol, sweep), **extra,
            "duration_seconds": observed_duration(sweep, extra),
            "paper": {"table2_none": regimes.PAPER_ROBOT, "table1_trpo_novel_continuous":
                      regimes.PAPER_REACHING},
        }
        return StageOutput(self.name, tables, provenance, protocol=protocol)

    def drawn(self, output: StageOutput) -> dict[str, Callable[[Path], Path]]:
        robot, reach = output.tables.get("robot"), output.tables.get("reaching")
        files = {}
        if robot is not None and len(robot):
            files[figures.ROBOT_HEATMAP_PNG] = lambda p: figures.robot_heatmap(robot, p)
        if reach is not None and len(reach):
            files[figures.REACHING_HEATMAP_PNG] = lambda p: figures.reaching_heatmap(reach, p)
        return {**files, "reading.md": text_writer(regimes.reading(robot, reach))}
