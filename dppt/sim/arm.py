"""The PR2 left arm: its kinematic constants (docs/design.md §3) and the command safety layer.

The numbers below are those of ``pr2_description`` (left arm, ``reflect=+1``) and are checked
against the compiled MJCF by ``tests/test_arm.py``. Commands are joint velocities (rad/s), held
for ``DT_COMMAND`` = 0.1 s each (10 Hz), ``T`` = 20 commands = 2 s (paper Sec. III-B, IV-A).

Before a trajectory reaches the simulator, :func:`safety_layer` plays the role of the PR2's
controllers: it clips every command to its joint's velocity limit and, like the PR2 safety
controller's soft limits, scales down commands that would carry a joint past its position range.
Both counts are returned so callers can report them; nothing is clipped silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

T = 20  #: commands per trajectory (paper: T = 20 time steps)
DT_COMMAND = 0.1  #: seconds each command is held (10 Hz)
N_JOINTS = 7

JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "forearm_roll",
          "wrist_flex", "wrist_roll")
JOINT_NAMES = tuple(f"l_{j}_joint" for j in JOINTS)
JOINT_AXES = ("z", "y", "x", "y", "x", "y", "x")
#: origin of each joint's body in its parent's frame (m); the pan joint's parent is torso_lift_link
JOINT_OFFSETS = ((0.0, 0.188, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), (0.4, 0.0, 0.0),
                 (0.0, 0.0, 0.0), (0.321, 0.0, 0.0), (0.0, 0.0, 0.0))
#: position limits (rad); +-inf for the continuous roll joints
LOWER = np.array([-0.7146, -0.5236, -0.8, -2.3213, -np.inf, -2.18, -np.inf])
UPPER = np.array([2.2854, 1.3963, 3.9, 0.0, np.inf, 0.0, np.inf])
VMAX = np.array([2.088, 2.082, 3.27, 3.3, 3.6, 3.078, 3.6])  #: velocity limits (rad/s)
EFFORT = np.array([30.0, 30.0, 30.0, 30.0, 30.0, 10.0, 10.0])  #: effort limits (Nm)
LINK_MASSES = {"l_shoulder_pan_link": 25.8, "l_shoulder_lift_link": 2.75,
               "l_upper_arm_roll_link": 6.02, "l_elbow_flex_link": 1.90,
               "l_forearm_roll_link": 2.58, "l_wrist_flex_link": 0.61,
               "l_gripper_palm_link": 0.58}
TORSO_HEIGHT = 0.74  #: torso_lift_link above the base (m)
TOOL_OFFSET = 0.18  #: tool frame beyond the wrist-roll axis (m)
GRIPPER_MAX_OPENING = 0.09  #: m, both fingers together
#: margin (rad) of the safety layer's soft limits inside the hard ones (the PR2 safety controller
#: also keeps soft limits about 0.1-0.15 rad inside its hard limits)
SOFT_LIMIT_MARGIN = 0.1

#: Home posture: the arm tucked beside the body, out of the camera's view of the table.
HOME_QPOS = np.array([1.1, -0.35, 3.0, -2.1, 0.0, -1.3, -0.6])


@dataclass(frozen=True)
class SafetyReport:
    """What the safety layer changed in a batch of trajectories."""

    velocity_clipped: int  #: command values clipped to the velocity limit
    position_clipped: int  #: command values reduced to keep a joint inside its soft limits
    total: int  #: command values in the batch

    @property
    def clipped_fraction(self) -> float:
        return (self.velocity_clipped + self.position_clipped) / max(self.total, 1)


def validate_trajectories(u: np.ndarray, name: str = "trajectories") -> np.ndarray:
    """Check a batch of velocity trajectories ``[B, T, 7]`` (or one ``[T, 7]``)."""
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 2:
        u = u[None]
    if u.ndim != 3 or u.shape[1:] != (T, N_JOINTS):
        raise ValueError(f"{name} must have shape [B, {T}, {N_JOINTS}] (rad/s) or "
                         f"[{T}, {N_JOINTS}], got {tuple(np.shape(u))}")
    if not np.all(np.isfinite(u)):
        raise ValueError(f"{name} contains NaN or inf values; all commands must be finite")
    return u


def safety_layer(u: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, SafetyReport]:
    """Clip commands to velocity limits and keep the commanded path inside the soft limits.

    ``u`` is ``[B, T, 7]`` rad/s, ``q0`` the ``[B, 7]`` (or ``[7]``) start posture. The commanded
    path ``q0 + cumsum(u) * DT_COMMAND`` is kept within ``[LOWER + margin, UPPER - margin]``;
    the real joints lag their commands, so they stay inside too (tested over 1000 random and
    saturated trajectories).
    """
    u = validate_trajectories(u)
    clipped = np.clip(u, -VMAX, VMAX)
    n_vel = int(np.count_nonzero(clipped != u))
    lo, hi = LOWER + SOFT_LIMIT_MARGIN, UPPER - SOFT_LIMIT_MARGIN
    q = np.broadcast_to(np.asarray(q0, dtype=np.float64), (u.shape[0], N_JOINTS)).copy()
    safe = clipped.copy()
    for k in range(T):
        q_next = np.clip(q + safe[:, k] * DT_COMMAND, np.minimum(q, lo), np.maximum(q, hi))
        safe[:, k] = (q_next - q) / DT_COMMAND
        q = q_next
    n_pos = int(np.count_nonzero(np.abs(safe - clipped) > 1e-12))
    return safe, SafetyReport(n_vel, n_pos, u.size)


def random_trajectories(n: int, rng: np.random.Generator, saturate: float = 0.0) -> np.ndarray:
    """Random smooth velocity trajectories ``[n, T, 7]`` for tests and benchmarks.

    Each joint follows a random sum of low-frequency sines at up to ``VMAX``; with
    ``saturate > 0`` a fraction of the trajectories is scaled to twice the limits (bang-bang
    like), so the safety layer has something to clip.
    """
    t = np.arange(T) * DT_COMMAND
    freq = rng.uniform(0.1, 1.0, size=(n, 1, N_JOINTS, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(n, 1, N_JOINTS, 3))
    amp = rng.uniform(0.0, 0.5, size=(n, 1, N_JOINTS, 3))
    u = (amp * np.sin(2 * np.pi * freq * t[None, :, None, None] + phase)).sum(-1) * VMAX
    if saturate > 0:
        hard = rng.random(n) < saturate
        u[hard] = 2.0 * np.sign(u[hard]) * VMAX
    return u
