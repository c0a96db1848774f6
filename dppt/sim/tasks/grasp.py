"""Grasping (paper Sec. IV-C, docs/design.md §4), in the ``robot`` world.

The task object stands on the table. The gripper closes at a fixed step (``CLOSE_STEP``) and the
rest of the trajectory should lift it. Reward: +2 if the object ends lifted clear of the table
(base ``LIFT_CLEARANCE`` above it) and held (within ``HOLD_RADIUS`` of the tool frame);
otherwise the continuous reach reward ``1 - sqrt(d)`` (decimetres) between the tool frame and the
object's grasp point when the gripper closes, so a touch scores about +1 (paper).
"""

from __future__ import annotations

import numpy as np

from dppt.sim.execution import Schedule
from dppt.sim.tasks.base import TABLE_Z, Outcome, Scene, Task
from dppt.sim.worlds import SUBSTEPS

CLOSE_STEP = 14  #: the gripper closes at command 14 (t = 1.4 s) of 20
LIFT_CLEARANCE = 0.03  #: m the object's base must be above the table at the end
HOLD_RADIUS = 0.035  #: m between tool frame and object grasp point at the end (between the fingers)
GRASP_HEIGHT = 0.03  #: grasp point above the object's base (middle of its body)


class Grasp(Task):
    name = "grasp"
    behaviour = "grasp"
    region = (0.40, 0.60, 0.0, 0.40)
    default_world = "robot"

    def schedule(self) -> Schedule:
        return Schedule(close_at=CLOSE_STEP * SUBSTEPS)

    def score(self, out: Outcome, sensors: np.ndarray, scenes: list[Scene]) -> None:
        grasp_point = sensors[:, :, self.object_sensor] + np.array([0.0, 0.0, GRASP_HEIGHT])
        tool = sensors[:, :, self.tool_sensor]
        end = -1
        at_close = CLOSE_STEP * SUBSTEPS
        lifted = sensors[:, end, self.object_sensor][:, 2] > TABLE_Z + LIFT_CLEARANCE
        held = np.linalg.norm(tool[:, end] - grasp_point[:, end], axis=-1) < HOLD_RADIUS
        out.success = lifted & held
        d_close = np.linalg.norm(tool[:, at_close] - grasp_point[:, at_close], axis=-1)
        out.reward = np.where(out.success, 2.0, self.distance_reward(d_close))
        out.extra["distance_at_close_m"] = d_close
        out.extra["tool_at_close"] = tool[:, at_close].copy()
        out.extra["object_final"] = sensors[:, end, self.object_sensor].copy()
