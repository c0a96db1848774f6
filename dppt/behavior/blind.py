"""Blind controllers: vision-free generators of the behaviour datasets (paper Sec. III-B).

The paper devised, per behaviour, a controller that "randomly generates action trajectories
irrespective of state" from a few demonstrated motions. Ours are parametric:

- ``grasp`` (also serves ``reach``): from the home posture to a via point above a random table
  point, down to a top-down grasp posture by command 13, held while the gripper closes (command
  14), then lifted. Postures come from IK of the tool frame (hand pointing down), interpolated on
  a precomputed grid; segments are minimum-jerk.
- ``throw``: from the throwing posture, an aiming turn of the shoulder, then a swing of
  shoulder, elbow and wrist whose velocity bells have random amplitudes, widths and timing
  relative to the fixed release (command 10).

Every trajectory is smooth, within the velocity limits and keeps the commanded path inside the
safety layer's soft position limits *by construction* (samples that would not are redrawn), so
the safety layer never has to change a blind trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from dppt.sim import arm
from dppt.sim.kinematics import Kinematics, waypoints_to_velocities
from dppt.sim.tasks.base import TABLE_Z
from dppt.sim.tasks.grasp import CLOSE_STEP, GRASP_HEIGHT
from dppt.sim.tasks.throw import RELEASE_STEP, THROW_HOME

BEHAVIOURS = ("grasp", "throw")


@dataclass(frozen=True)
class GraspBlindConfig:
    """Random reach-descend-lift motions; lengths in metres, steps are command indices."""

    region: tuple[float, float, float, float] = (0.33, 0.67, -0.07, 0.47)  #: x0, x1, y0, y1
    grasp_height_jitter: float = 0.01  #: +- around the object's grasp height
    above: tuple[float, float] = (0.06, 0.12)  #: via point height above the grasp point
    #: lateral jitter of the via point (small: each extra random degree of freedom the 5-D latent
    #: must encode costs end-point accuracy; 3 cm gave 4.4 cm reconstruction error, 1 cm 1.9 cm)
    via_offset: float = 0.01
    approach_steps: tuple[int, int] = (9, 11)  #: the via point is reached at one of these
    grasp_step: int = CLOSE_STEP - 1  #: at the grasp posture by here, held to CLOSE_STEP + 1
    lift: tuple[float, float] = (0.06, 0.14)  #: lift height at the end
    lift_offset: float = 0.01  #: lateral drift while lifting
    grid_step: float = 0.02  #: IK grid resolution


@dataclass(frozen=True)
class ThrowBlindConfig:
    """Aim-and-swing motions from ``THROW_HOME``; amplitudes in rad/s, times in commands."""

    aim: tuple[float, float] = (-0.55, 0.45)  #: shoulder-pan turn before the swing (rad)
    elbow: tuple[float, float] = (2.2, 3.2)  #: elbow extension bell amplitude
    lift: tuple[float, float] = (0.5, 1.8)  #: shoulder-lift bell amplitude (forward swing)
    wrist: tuple[float, float] = (1.5, 3.0)  #: wrist-flex flick amplitude
    width: tuple[float, float] = (3.0, 6.0)  #: bell width (commands)
    centre: tuple[float, float] = (RELEASE_STEP - 2.0, RELEASE_STEP + 0.5)  #: bell peak time
    home: tuple[float, ...] = field(default_factory=lambda: tuple(THROW_HOME))


def _soft_ok(q0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Which trajectories ``[n, T, 7]`` stay within velocity and soft position limits."""
    path = q0 + np.cumsum(u, axis=1) * arm.DT_COMMAND
    lo, hi = arm.LOWER + arm.SOFT_LIMIT_MARGIN, arm.UPPER - arm.SOFT_LIMIT_MARGIN
    in_pos = np.all((path >= lo - 1e-9) & (path <= hi + 1e-9), axis=(1, 2))
    return in_pos & np.all(np.abs(u) <= arm.VMAX, axis=(1, 2))


class IKGrid:
    """Top-down IK solutions on a grid of table points at a few heights, bilinearly interpolated.

    Solving IK for every one of 10 000 random motions would take minutes; the solution field is
    smooth (continuation from neighbouring grid points), so interpolation is accurate to a few mm,
    and the dataset records where each motion really ended anyway.
    """

    def __init__(self, region: tuple[float, float, float, float], heights: np.ndarray,
                 step: float, kin: Kinematics | None = None) -> None:
        kin = kin or Kinematics()
        x0, x1, y0, y1 = region
        self.xs = np.arange(x0 - step, x1 + 2 * step, step)
        self.ys = np.arange(y0 - step, y1 + 2 * step, step)
        self.zs = np.asarray(heights, dtype=np.float64)
        self.q = np.empty((len(self.zs), len(self.xs), len(self.ys), arm.N_JOINTS))
        self.err = np.empty(self.q.shape[:3])
        for k, z in enumerate(self.zs):
            for i, x in enumerate(self.xs):
                seed = self.q[k, i - 1, 0] if i else (self.q[k - 1, 0, 0] if k else None)
                for j, y in enumerate(self.ys):
                    q, e = kin.inverse(np.array([x, y, z]), q_init=seed, iters=300)
                    self.q[k, i, j], self.err[k, i, j] = q, e
                    seed = q

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Postures ``[n, 7]`` for points ``[n, 3]`` (z snapped between grid heights linearly)."""
        p = np.asarray(points, dtype=np.float64)
        fx = np.interp(p[:, 0], self.xs, np.arange(len(self.xs)))
        fy = np.interp(p[:, 1], self.ys, np.arange(len(self.ys)))
        fz = np.interp(p[:, 2], self.zs, np.arange(len(self.zs)))
        out = np.zeros((len(p), arm.N_JOINTS))
        for corner in range(8):
            ix = np.minimum(np.floor(fx).astype(int) + (corner & 1), len(self.xs) - 1)
            iy = np.minimum(np.floor(fy).astype(int) + (corner >> 1 & 1), len(self.ys) - 1)
            iz = np.minimum(np.floor(fz).astype(int) + (corner >> 2 & 1), len(self.zs) - 1)
            w = ((1 - np.abs(fx - ix)).clip(0) * (1 - np.abs(fy - iy)).clip(0)
                 * (1 - np.abs(fz - iz)).clip(0))
            out += w[:, None] * self.q[iz, ix, iy]
        return out


@lru_cache(maxsize=4)
def ik_grid(region: tuple[float, float, float, float], step: float) -> IKGrid:
    """The IK grid of a region, built once per process (about 7 s at 2 cm)."""
    z_grasp = TABLE_Z + GRASP_HEIGHT
    return IKGrid(region, z_grasp + np.array([-0.02, 0.04, 0.10, 0.16]), step)


def grasp_trajectories(n: int, rng: np.random.Generator, config: GraspBlindConfig | None = None,
                       grid: IKGrid | None = None) -> np.ndarray:
    """``n`` blind grasp motions ``[n, 20, 7]`` (rad/s) from ``arm.HOME_QPOS``."""
    c = config or GraspBlindConfig()
    z_grasp = TABLE_Z + GRASP_HEIGHT
    grid = grid or ik_grid(c.region, c.grid_step)
    out = np.empty((0, arm.T, arm.N_JOINTS))
    home = arm.HOME_QPOS
    while len(out) < n:
        m = 2 * (n - len(out)) + 8
        x0, x1, y0, y1 = c.region
        target = np.column_stack([rng.uniform(x0, x1, m), rng.uniform(y0, y1, m),
                                  z_grasp + rng.uniform(-1, 1, m) * c.grasp_height_jitter])
        via = target + np.column_stack([rng.normal(0, c.via_offset, (m, 2)),
                                        rng.uniform(*c.above, m)])
        lift = target + np.column_stack([rng.normal(0, c.lift_offset, (m, 2)),
                                         rng.uniform(*c.lift, m)])
        q_via, q_grasp, q_lift = grid(via), grid(target), grid(lift)
        k_app = rng.integers(c.approach_steps[0], c.approach_steps[1] + 1, m)
        u = np.stack([waypoints_to_velocities(home, [
            (int(k_app[i]), q_via[i]), (c.grasp_step, q_grasp[i]),
            (c.grasp_step + 2, q_grasp[i]), (arm.T, q_lift[i])]) for i in range(m)])
        out = np.concatenate([out, u[_soft_ok(home, u)]])
    return out[:n]


def _bell(t: np.ndarray, centre: np.ndarray, width: np.ndarray) -> np.ndarray:
    """sin^2 velocity bells (smooth, zero at both ends), ``[n, T]``."""
    phase = (t[None] - centre[:, None]) / width[:, None] + 0.5
    return np.where((phase > 0) & (phase < 1), np.sin(np.pi * phase) ** 2, 0.0)


def throw_trajectories(n: int, rng: np.random.Generator,
                       config: ThrowBlindConfig | None = None) -> np.ndarray:
    """``n`` blind throwing motions ``[n, 20, 7]`` (rad/s) from ``THROW_HOME``."""
    c = config or ThrowBlindConfig()
    home = np.asarray(c.home)
    t = np.arange(arm.T) + 0.5
    out = np.empty((0, arm.T, arm.N_JOINTS))
    while len(out) < n:
        m = 2 * (n - len(out)) + 8
        u = np.zeros((m, arm.T, arm.N_JOINTS))
        aim = rng.uniform(*c.aim, m)
        aim_bell = _bell(t, np.full(m, 3.5), np.full(m, 6.0))
        u[:, :, 0] = aim[:, None] * aim_bell / (aim_bell.sum(1, keepdims=True) * arm.DT_COMMAND)
        centre, width = rng.uniform(*c.centre, m), rng.uniform(*c.width, m)
        swing = _bell(t, centre, width)
        u[:, :, 3] = rng.uniform(*c.elbow, m)[:, None] * swing
        u[:, :, 1] = rng.uniform(*c.lift, m)[:, None] * swing
        u[:, :, 5] = rng.uniform(*c.wrist, m)[:, None] * _bell(t, centre + 0.5, width * 0.8)
        out = np.concatenate([out, u[_soft_ok(home, u)]])
    return out[:n]
