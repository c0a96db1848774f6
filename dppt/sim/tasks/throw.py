"""Ball throwing (paper Sec. IV-C, docs/design.md §4), in the ``robot`` world.

The ball starts in the gripper (held by the ``ball_in_hand`` weld) and is released at the fixed
step ``RELEASE_STEP``; the task object stands farther away on the table. Qualitative reward, as
the paper's operator gave it: +2 if the ball hits the object before it first lands (or within
``HIT_GRACE_S`` after, a bounce into it), +1 if it first lands within ``CLOSE_RADIUS`` of the
object, -1 otherwise. Hits are detected geometrically from the recorded ball and object
positions (ball centre within ``BALL_RADIUS + OBJECT_RADIUS`` of the object's vertical axis).
"""

from __future__ import annotations

import mujoco
import numpy as np

from dppt.sim.execution import Schedule
from dppt.sim.tasks.base import TABLE_Z, Outcome, Scene, Task
from dppt.sim.worlds import SUBSTEPS

RELEASE_STEP = 10  #: the gripper releases the ball at command 10 (t = 1.0 s) of 20
FLIGHT_S = 0.2  #: seconds simulated after the 2 s trajectory (blind throws land by 1.7 s)
BALL_RADIUS = 0.025
OBJECT_RADIUS = 0.03  #: the object's horizontal half-width, for hit detection
OBJECT_HEIGHT = 0.1
CLOSE_RADIUS = 0.2  #: m: "landed closely" (+1)
HIT_GRACE_S = 0.05
#: start posture: forearm raised, ball in hand, ready to swing forward
THROW_HOME = np.array([0.25, -0.35, 0.0, -1.9, 0.0, -0.6, 0.0])


class Throw(Task):
    name = "throw"
    behaviour = "throw"
    region = (0.8, 1.2, 0.0, 0.6)  #: where the object stands; the demonstrated throws aim here
    home = THROW_HOME
    default_world = "robot"

    def schedule(self) -> Schedule:
        extra = int(round(FLIGHT_S / self.model.opt.timestep))
        return Schedule(release_at=RELEASE_STEP * SUBSTEPS, extra_steps=extra)

    def place_extra(self, data: mujoco.MjData, scene: Scene) -> None:
        mujoco.mj_kinematics(self.model, data)
        palm = self.model.body("l_gripper_palm_link").id
        rot = data.xmat[palm].reshape(3, 3)
        data.qpos[self.ball_qpos:self.ball_qpos + 3] = data.xpos[palm] + 0.16 * rot[:, 0]
        data.qpos[self.ball_qpos + 3:self.ball_qpos + 7] = data.xquat[palm]

    def landing(self, ball: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First touchdown after release, for ball paths ``[B, nstep, 3]``: (index, point)."""
        start = RELEASE_STEP * SUBSTEPS
        on_table = (ball[:, :, 2] <= TABLE_Z + BALL_RADIUS + 0.004) & (
            np.abs(ball[:, :, 0] - 1.05) < 0.75) & (np.abs(ball[:, :, 1] - 0.15) < 0.75)
        on_floor = ball[:, :, 2] <= BALL_RADIUS + 0.004
        down = (on_table | on_floor)
        down[:, :start] = False
        landed = down.any(axis=1)
        idx = np.where(landed, down.argmax(axis=1), ball.shape[1] - 1)
        return idx, ball[np.arange(len(ball)), idx]

    def score(self, out: Outcome, sensors: np.ndarray, scenes: list[Scene]) -> None:
        ball = sensors[:, :, self.ball_sensor]
        obj = sensors[:, :, self.object_sensor]
        idx, point = self.landing(ball)
        grace = int(round(HIT_GRACE_S / self.model.opt.timestep))
        steps = np.arange(ball.shape[1])[None]
        window = (steps >= RELEASE_STEP * SUBSTEPS) & (steps <= idx[:, None] + grace)
        rel = ball - obj
        height = np.clip(rel[:, :, 2], 0.0, OBJECT_HEIGHT)
        gap = np.sqrt(rel[:, :, 0] ** 2 + rel[:, :, 1] ** 2 + (rel[:, :, 2] - height) ** 2)
        hit = ((gap <= BALL_RADIUS + OBJECT_RADIUS) & window).any(axis=1)
        obj0 = np.stack([s.object_pos for s in scenes])
        close = np.linalg.norm(point[:, :2] - obj0[:, :2], axis=-1) <= CLOSE_RADIUS
        out.reward = np.select([hit, close], [2.0, 1.0], default=-1.0)
        out.success = hit
        out.extra["landing"] = point
        out.extra["landing_distance_m"] = np.linalg.norm(point[:, :2] - obj0[:, :2], axis=-1)
