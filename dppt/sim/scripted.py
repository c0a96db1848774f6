"""Scripted (vision-free, hand-written) motions: the reference grasp and blind-ish reaches.

They are what the tests use to show a grasp can succeed and a miss fails, and what
``dppt bench`` executes in both worlds to measure the sim-to-robot gap. Each is a few IK
waypoints joined by minimum-jerk segments, slow enough to stay under the velocity limits.
"""

from __future__ import annotations

import numpy as np

from dppt.sim.kinematics import Kinematics, waypoints_to_velocities
from dppt.sim.tasks.grasp import CLOSE_STEP, GRASP_HEIGHT


def scripted_grasp(kin: Kinematics, home: np.ndarray, object_pos: np.ndarray,
                   offset: np.ndarray | None = None) -> np.ndarray:
    """Approach above the object, descend, hold while the gripper closes, lift. ``[20, 7]``.

    ``offset`` (m) shifts every waypoint (a deliberate miss when it is a few cm).
    """
    p = np.asarray(object_pos, dtype=np.float64) + (0 if offset is None else offset)
    grasp = p + [0.0, 0.0, GRASP_HEIGHT]
    q_grasp, _ = kin.inverse(grasp, iters=400)
    q_above, _ = kin.inverse(grasp + [0.0, 0.0, 0.10], q_init=q_grasp, iters=400)
    q_lift, _ = kin.inverse(grasp + [0.0, 0.0, 0.15], q_init=q_grasp, iters=400)
    return waypoints_to_velocities(home, [(CLOSE_STEP - 4, q_above), (CLOSE_STEP - 1, q_grasp),
                                          (CLOSE_STEP + 1, q_grasp), (20, q_lift)])


def blindish_reaches(kin: Kinematics, home: np.ndarray, n: int, rng: np.random.Generator,
                     region: tuple[float, float, float, float]) -> np.ndarray:
    """``n`` reach-and-lift motions to random table points of ``region``, ``[n, 20, 7]``."""
    x0, x1, y0, y1 = region
    out = np.empty((n, 20, 7))
    for i in range(n):
        target = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), 0.4])
        out[i] = scripted_grasp(kin, home, target)
    return out
