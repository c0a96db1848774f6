"""Reaching (paper Sec. IV-B, design.md §4): move the tool frame over a 2-D target on the table.

Runs in the ``sim`` world with the grasp behaviour. The reward compares the final 2-D tool
position ``p`` with the target ``p*``: continuous ``r = 1 - ||p - p*||^(1/2)`` (decimetres), or
its discretisation to {+1, +0.5, -0.5, -1}. The paper gives only the four levels; the bin edges
(0.75, 0, -0.75) are inferred from Table I and documented in :func:`discretise`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dppt.sim.tasks.base import PARK, Outcome, Scene, Task, check_choice

REWARD_TYPES = ("continuous", "discrete")


def discretise(r: np.ndarray) -> np.ndarray:
    """+1 if r >= 0.75, +0.5 if 0 <= r < 0.75, -0.5 if -0.75 < r < 0, -1 otherwise."""
    r = np.asarray(r, dtype=np.float64)
    return np.select([r >= 0.75, r >= 0.0, r > -0.75], [1.0, 0.5, -0.5], default=-1.0)


class Reach(Task):
    name = "reach"
    behaviour = "grasp"
    region = (0.38, 0.62, -0.02, 0.42)  #: targets: where the tool can point down at the table

    def __init__(self, world=None, nthread=None, reward_type: str = "continuous", **kw) -> None:
        super().__init__(world, nthread, **kw)
        self.reward_type = check_choice("reward_type", reward_type, REWARD_TYPES)

    def object_start(self, scene: Scene) -> np.ndarray:
        return PARK  # no object: the target is a point

    def place_extra(self, data: mujoco.MjData, scene: Scene) -> None:
        marker = self.model.body("target").mocapid[0]
        data.mocap_pos[marker] = scene.object_pos + [0.0, 0.0, 0.001]

    def reward(self, tool_xy: np.ndarray, target_xy: np.ndarray,
               reward_type: str | None = None) -> np.ndarray:
        """Reward of final tool positions against targets (both ``[..., 2]``, metres)."""
        kind = check_choice("reward_type", reward_type or self.reward_type, REWARD_TYPES)
        r = self.distance_reward(np.linalg.norm(np.asarray(tool_xy) - target_xy, axis=-1))
        return r if kind == "continuous" else discretise(r)

    def score(self, out: Outcome, sensors: np.ndarray, scenes: list[Scene]) -> None:
        targets = np.stack([s.object_pos[:2] for s in scenes])
        out.reward = self.reward(out.tool_final[:, :2], targets)
        out.success = np.linalg.norm(out.tool_final[:, :2] - targets, axis=-1) < 0.02
        out.extra["continuous"] = self.reward(out.tool_final[:, :2], targets, "continuous")
        out.extra["discrete"] = discretise(out.extra["continuous"])
