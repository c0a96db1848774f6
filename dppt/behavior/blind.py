"""Blind controllers: vision-free generators of the behaviour datasets (paper Sec. III-B;
docs/design.md §5, *Blind controllers*).

- ``grasp`` (also serves ``reach``): :func:`grasp_trajectories`, parametric
  (:class:`GraspBlindConfig`): home posture → via point above a random table point → top-down
  grasp posture by command 13, held while the gripper closes (command 14) → lift. Postures come
  from IK of the tool frame interpolated on a grid (:class:`IKGrid`); segments are minimum-jerk.
- ``throw``: :func:`throw_trajectories`, demonstration-based (:class:`ThrowBlindConfig`): a
  random bilinear interpolation of the nine stored demonstrations (``THROW_DEMONSTRATIONS``, one
  6-parameter swing per target of a 3 x 3 grid in the throw region, ``THROW_PARAMS``) plus a
  small jitter of every parameter; :func:`record_throw_demonstrations` regenerates them.

Both return ``[n, 20, 7]`` joint-velocity commands (rad/s), smooth, within the velocity limits
and keeping the commanded path inside the safety layer's soft position limits by construction
(samples that would not are redrawn), so the safety layer never changes a blind trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from dppt.sim import arm
from dppt.sim.kinematics import Kinematics, waypoints_to_velocities
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import PARK, TABLE_Z, Scene
from dppt.sim.tasks.grasp import CLOSE_STEP, GRASP_HEIGHT
from dppt.sim.tasks.throw import RELEASE_STEP, THROW_HOME

BEHAVIOURS = ("grasp", "throw")


@dataclass(frozen=True)
class GraspBlindConfig:
    """Random reach-descend-lift motions; lengths in metres, steps are command indices."""

    region: tuple[float, float, float, float] = (0.33, 0.67, -0.07, 0.47)  #: x0, x1, y0, y1
    grasp_height_jitter: float = 0.01  #: +- around the object's grasp height
    above: tuple[float, float] = (0.06, 0.12)  #: via point height above the grasp point
    #: lateral jitter of the via point; small, because each extra random degree of freedom the
    #: 5-D latent must encode costs end-point accuracy (docs/design.md §5)
    via_offset: float = 0.01
    approach_steps: tuple[int, int] = (9, 11)  #: the via point is reached at one of these
    grasp_step: int = CLOSE_STEP - 1  #: at the grasp posture by here, held to CLOSE_STEP + 1
    lift: tuple[float, float] = (0.06, 0.14)  #: lift height at the end
    lift_offset: float = 0.01  #: lateral drift while lifting
    grid_step: float = 0.02  #: IK grid resolution


#: the parameters of one throw, in the order of a parameter vector: the shoulder-pan aiming turn
#: (rad), the sin^2 velocity-bell amplitudes of elbow extension, shoulder lift (forward swing) and
#: wrist flex (rad/s), the swing bell's width and peak time (commands)
THROW_PARAMS = ("aim", "elbow", "lift", "wrist", "width", "centre")
#: the demonstrator's nominal swing: elbow, moderate shoulder lift and a wrist flick peaking just
#: before the release at command 10; each demonstration turns ``aim`` and scales the three
#: amplitudes together (how hard it throws)
THROW_NOMINAL = (0.0, 2.0, 0.6, 2.0, 4.5, RELEASE_STEP - 0.75)
#: where the demonstrations aim: a 3 x 3 grid (x outer, y inner) over the middle 70 % of the throw
#: task's region (x 0.8-1.2, y 0-0.6 m), so that the spread of the similar motions and the
#: VAE prior's tails still land inside it
THROW_TARGETS = tuple((x, y) for x in (0.86, 1.0, 1.14) for y in (0.09, 0.3, 0.51))
#: the recorded demonstrations, one parameter vector (``THROW_PARAMS``) per target of
#: ``THROW_TARGETS``: found by ``record_throw_demonstrations()`` in ``sim`` (each lands within
#: a few mm of its target on the empty table); data, kept here so the dataset does not depend on
#: re-running the search
THROW_DEMONSTRATIONS = (
    (-0.3624, 1.7787, 0.5336, 1.7787, 4.5, 9.25),
    (-0.1291, 1.7844, 0.5353, 1.7844, 4.5, 9.25),
    (0.0911, 1.8657, 0.5597, 1.8657, 4.5, 9.25),
    (-0.3479, 2.0129, 0.6039, 2.0129, 4.5, 9.25),
    (-0.1453, 2.017, 0.6051, 2.017, 4.5, 9.25),
    (0.0481, 2.0871, 0.6261, 2.0871, 4.5, 9.25),
    (-0.3357, 2.2338, 0.6701, 2.2338, 4.5, 9.25),
    (-0.1576, 2.238, 0.6714, 2.238, 4.5, 9.25),
    (0.0144, 2.2996, 0.6899, 2.2996, 4.5, 9.25),
)


@dataclass(frozen=True)
class ThrowBlindConfig:
    """Throws similar to a few demonstrations (paper Sec. III-B); see :func:`throw_trajectories`.

    The paper derived each blind controller from "several motion samples" demonstrated to the
    robot. Here a scripted demonstrator (:func:`record_throw_demonstrations`) recorded one
    throw per target of a grid inside the throw task's region; the controller produces motions
    around them, so its landings fill the region and centre on it. Parameters follow
    ``THROW_PARAMS``; amplitudes in rad/s, times in commands.
    """

    #: the demonstrations' targets (x, y) on the table, a row-major grid of ``grid`` points
    targets: tuple[tuple[float, float], ...] = THROW_TARGETS
    #: the demonstrated throws, one parameter vector per target
    demonstrations: tuple[tuple[float, ...], ...] = THROW_DEMONSTRATIONS
    grid: tuple[int, int] = (3, 3)  #: demonstrations per row (x) and per column (y)
    #: standard deviation of the Gaussian jitter of each parameter around the interpolated
    #: demonstration (about 1 cm of landing each); small, because the VAE scales each joint to
    #: unit variance (docs/design.md §5; docs/decisions.md, *Blind controllers*)
    jitter: tuple[float, ...] = (0.01, 0.02, 0.01, 0.03, 0.03, 0.03)
    home: tuple[float, ...] = field(default_factory=lambda: tuple(THROW_HOME))


def _soft_ok(q0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Which trajectories ``[n, T, 7]`` stay within velocity and soft position limits."""
    path = q0 + np.cumsum(u, axis=1) * arm.DT_COMMAND
    lo, hi = arm.LOWER + arm.SOFT_LIMIT_MARGIN, arm.UPPER - arm.SOFT_LIMIT_MARGIN
    in_pos = np.all((path >= lo - 1e-9) & (path <= hi + 1e-9), axis=(1, 2))
    return in_pos & np.all(np.abs(u) <= arm.VMAX, axis=(1, 2))


class IKGrid:
    """Top-down IK solutions on a grid of table points at a few heights, bilinearly interpolated.

    ``region`` is (x0, x1, y0, y1) in metres, ``heights`` the grid's z values (m), ``step`` its
    spacing (m). The solution field is smooth (each solve starts from its neighbour's), so
    interpolation is accurate to a few mm; the dataset records where each motion really ended.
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
    """The IK grid of a region at spacing ``step`` (m), built once per process (cached)."""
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


def throw_motion(params: np.ndarray) -> np.ndarray:
    """The velocity commands ``[n, 20, 7]`` of throw parameter vectors ``[n, 6]``
    (``THROW_PARAMS``): an aiming turn of the shoulder pan (a bell over commands 0.5-6.5), then
    synchronous bells of shoulder lift and elbow and a slightly later, narrower wrist flick."""
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    aim, elbow, lift, wrist, width, centre = p.T
    m = len(p)
    t = np.arange(arm.T) + 0.5
    u = np.zeros((m, arm.T, arm.N_JOINTS))
    aim_bell = _bell(t, np.full(m, 3.5), np.full(m, 6.0))
    u[:, :, 0] = aim[:, None] * aim_bell / (aim_bell.sum(1, keepdims=True) * arm.DT_COMMAND)
    swing = _bell(t, centre, width)
    u[:, :, 3] = elbow[:, None] * swing
    u[:, :, 1] = lift[:, None] * swing
    u[:, :, 5] = wrist[:, None] * _bell(t, centre + 0.5, width * 0.8)
    return u


def throw_landings(params: np.ndarray, task=None) -> np.ndarray:
    """Where throws ``[n, 6]`` first land ``[n, 2]``, executed in ``sim`` on the empty table."""
    own = task is None
    task = task or make_task("throw", "sim")
    try:
        out = task.execute(throw_motion(params), Scene(0, PARK.copy()))
    finally:
        if own:
            task.close()
    return out.extra["landing"][:, :2]


def demonstrate_throw(target: tuple[float, float], task=None, iters: int = 10,
                      tol: float = 1e-3) -> np.ndarray:
    """The scripted demonstrator: the throw that lands on ``target``, found in ``sim``.

    Varies two things of the ``THROW_NOMINAL`` swing, as a person aiming a throw would: the
    aiming turn, and the swing's strength (one factor on the elbow, shoulder-lift and wrist
    amplitudes), by Newton's method with finite-difference Jacobians (three throws per
    iteration; converges in 2-4). Returns the parameter vector (rounded to 1e-4, as stored).
    """
    nominal = np.array(THROW_NOMINAL, dtype=np.float64)
    strength = np.array([0.0, 1.0, 1.0, 1.0, 0.0, 0.0])  # which amplitudes the strength scales

    def throw(aim_scale: np.ndarray) -> np.ndarray:
        p = nominal * np.where(strength > 0, aim_scale[:, 1:2], 1.0)
        p[:, 0] = aim_scale[:, 0]
        return p

    x = np.array([nominal[0], 1.0])
    goal = np.asarray(target, dtype=np.float64)
    step = 1e-2
    for _ in range(iters):
        probe = np.stack([x, x + [step, 0.0], x + [0.0, step]])
        land = throw_landings(throw(probe), task)
        err = goal - land[0]
        if np.linalg.norm(err) < tol:
            break
        jac = (land[1:] - land[0]).T / step
        x = x + np.linalg.solve(jac, err)
    return np.round(throw(x[None])[0], 4)


def record_throw_demonstrations(targets=THROW_TARGETS) -> tuple[tuple[float, ...], ...]:
    """Re-run the demonstrator for every target: what ``THROW_DEMONSTRATIONS`` stores."""
    with make_task("throw", "sim") as task:
        return tuple(tuple(float(v) for v in demonstrate_throw(t, task)) for t in targets)


def throw_parameters(n: int, rng: np.random.Generator,
                     config: ThrowBlindConfig | None = None) -> np.ndarray:
    """``n`` throw parameter vectors ``[n, 6]`` similar to the demonstrations.

    A random point of the demonstrations' grid (uniform over its cells) gives a bilinear
    interpolation of the four neighbouring demonstrations; every parameter is then jittered.
    """
    c = config or ThrowBlindConfig()
    rows, cols = c.grid
    demos = np.asarray(c.demonstrations, dtype=np.float64)
    if demos.shape != (rows * cols, len(THROW_PARAMS)) or len(c.targets) != rows * cols:
        raise ValueError(f"a ThrowBlindConfig needs {rows} x {cols} targets and demonstrations "
                         f"of {len(THROW_PARAMS)} parameters, got {len(c.targets)} targets and "
                         f"demonstrations of shape {demos.shape}")
    demos = demos.reshape(rows, cols, -1)
    gx, gy = rng.uniform(0, rows - 1, n), rng.uniform(0, cols - 1, n)
    ix, iy = np.minimum(gx.astype(int), rows - 2), np.minimum(gy.astype(int), cols - 2)
    fx, fy = (gx - ix)[:, None], (gy - iy)[:, None]
    p = ((1 - fx) * (1 - fy) * demos[ix, iy] + fx * (1 - fy) * demos[ix + 1, iy]
         + (1 - fx) * fy * demos[ix, iy + 1] + fx * fy * demos[ix + 1, iy + 1])
    return p + rng.standard_normal(p.shape) * np.asarray(c.jitter)


def throw_trajectories(n: int, rng: np.random.Generator,
                       config: ThrowBlindConfig | None = None) -> np.ndarray:
    """``n`` blind throwing motions ``[n, 20, 7]`` (rad/s) from ``THROW_HOME``, similar to the
    demonstrations (:func:`throw_parameters`); samples outside the limits are redrawn."""
    c = config or ThrowBlindConfig()
    home = np.asarray(c.home)
    out = np.empty((0, arm.T, arm.N_JOINTS))
    while len(out) < n:
        m = 2 * (n - len(out)) + 8
        u = throw_motion(throw_parameters(m, rng, c))
        out = np.concatenate([out, u[_soft_ok(home, u)]])
    return out[:n]
