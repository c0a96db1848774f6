"""Every stage, in dependency order (:data:`STAGES`, :func:`get_stage`): one per protocol of
:mod:`dppt.protocols`, each in the module named after its notebook.
"""

from __future__ import annotations

from typing import Any

from dppt.reproduce.stages.base import Stage
from dppt.reproduce.stages.behavior_models import BehaviorStage
from dppt.reproduce.stages.behavior_study import BehaviorStudyStage
from dppt.reproduce.stages.draws import DrawsStage
from dppt.reproduce.stages.perception import PerceptionStage
from dppt.reproduce.stages.reaching import ReachingStage
from dppt.reproduce.stages.regimes import RegimesStage
from dppt.reproduce.stages.robot_tasks import RobotTasksStage

#: every stage, in dependency order
STAGES: dict[str, Stage] = {s.name: s for s in (BehaviorStage(), PerceptionStage(),
                                                ReachingStage(), RobotTasksStage(),
                                                RegimesStage(), DrawsStage(),
                                                BehaviorStudyStage())}


def get_stage(name: Any) -> Stage:
    if name not in STAGES:
        raise ValueError(f"stage must be one of {tuple(STAGES)}, got {name!r}")
    return STAGES[name]
