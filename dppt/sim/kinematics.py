"""Forward and inverse kinematics of the tool frame (design.md §3), on the compiled MuJoCo model.

Used by the tasks (tool position), the blind controllers (IK of random table points) and the
tests (scripted grasps). Kinematics are identical in both worlds.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dppt.sim import arm
from dppt.sim.worlds import arm_ids, load_model

#: IK seed for top-down hand postures over the table (elbow up, hand down)
DOWN_SEED = np.array([0.5, -0.25, 2.0, -1.6, 1.2, -1.1, -1.1])


class Kinematics:
    """Tool-frame forward kinematics and damped-least-squares IK for the left arm."""

    def __init__(self, model: mujoco.MjModel | None = None) -> None:
        self.model = model if model is not None else load_model("sim")
        self.data = mujoco.MjData(self.model)
        ids = arm_ids(self.model)
        self.qadr, self.dof = ids["qpos"], ids["dof"]
        self.tool = self.model.site("tool").id

    def _set(self, q: np.ndarray) -> None:
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def tool_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of the tool frame at joint angles q."""
        self._set(np.asarray(q, dtype=np.float64))
        return self.data.site_xpos[self.tool].copy(), self.data.site_xmat[self.tool].reshape(3, 3)

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """Tool-frame positions for one posture (7,) -> (3,) or a batch (N, 7) -> (N, 3)."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 1:
            return self.tool_pose(q)[0]
        return np.stack([self.tool_pose(qi)[0] for qi in q])

    def inverse(self, target: np.ndarray, q_init: np.ndarray | None = None,
                down: bool = True, iters: int = 200, tol: float = 1e-4,
                damping: float = 1e-2) -> tuple[np.ndarray, float]:
        """Joint angles that put the tool at ``target`` (and its x-axis pointing down if ``down``).

        Damped least squares, joint limits enforced with a margin. Returns (q, position error m).
        """
        q = np.array(DOWN_SEED if q_init is None else q_init, dtype=np.float64)
        margin = arm.SOFT_LIMIT_MARGIN + 0.02  # solutions the safety layer will not clip
        lo = np.where(np.isfinite(arm.LOWER), arm.LOWER + margin, -np.pi)
        hi = np.where(np.isfinite(arm.UPPER), arm.UPPER - margin, np.pi)
        mid = np.where(np.isfinite(arm.LOWER), 0.5 * (lo + hi), 0.0)
        jacp = np.zeros((3, self.model.nv))
        jacr = np.zeros((3, self.model.nv))
        err = np.inf
        for _ in range(iters):
            pos, rot = self.tool_pose(q)
            e_pos = np.asarray(target) - pos
            err = float(np.linalg.norm(e_pos))
            mujoco.mj_jacSite(self.model, self.data, jacp, jacr, self.tool)
            J, e = jacp[:, self.dof], e_pos
            if down:
                # align the tool x-axis with -z: rotation error = x_tool x (-z)
                e_rot = np.cross(rot[:, 0], np.array([0.0, 0.0, -1.0]))
                J = np.vstack([J, 0.3 * jacr[:, self.dof]])
                e = np.concatenate([e_pos, 0.3 * e_rot])
                if err < tol and np.linalg.norm(e_rot) < 1e-3:
                    break
            elif err < tol:
                break
            J_pinv = J.T @ np.linalg.inv(J @ J.T + damping**2 * np.eye(J.shape[0]))
            # secondary task in the null space: stay near the middle of the joint ranges
            dq = J_pinv @ e + (np.eye(arm.N_JOINTS) - J_pinv @ J) @ (0.1 * (mid - q))
            q = np.clip(q + np.clip(dq, -0.3, 0.3), lo, hi)
        return q, err


def minimum_jerk(q_from: np.ndarray, q_to: np.ndarray, n: int) -> np.ndarray:
    """``n`` postures after ``q_from`` along a minimum-jerk path ending at ``q_to``."""
    s = np.arange(1, n + 1) / n
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return q_from + blend[:, None] * (np.asarray(q_to) - q_from)


def waypoints_to_velocities(q0: np.ndarray, waypoints: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """Velocity commands ``[T, 7]`` that follow minimum-jerk segments through postures.

    ``waypoints`` is a list of (command index, posture) with increasing indices <= T; after the
    last one the arm holds still.
    """
    path = [np.asarray(q0, dtype=np.float64)]
    k = 0
    for step, q in waypoints:
        if step <= k:
            raise ValueError(f"waypoint steps must increase, got {step} after {k}")
        path.extend(minimum_jerk(path[-1], q, step - k))
        k = step
    while len(path) < arm.T + 1:
        path.append(path[-1])
    path = np.stack(path[: arm.T + 1])
    return np.diff(path, axis=0) / arm.DT_COMMAND
