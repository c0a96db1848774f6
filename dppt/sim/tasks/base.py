"""What every task shares: scenes from seeds, observations, batched execution (docs/design.md §4).

A task (dm_control-suite style: a short module per task in this package) says where its object
goes, which start posture and gripper schedule it uses, and how an executed episode is scored.
Everything else (the safety layer, the robot world's execution noise, ``mujoco.rollout``, the
camera) lives here once.

A task owns native resources once used: an EGL renderer (after the first ``render`` or
``observe``) and a rollout thread pool (after the first ``execute``). ``close()`` frees them;
a task is also a context manager (``with make_task("grasp", "robot") as task: ...``), and
whatever is still open at interpreter exit is closed by :mod:`dppt.sim.lifecycle`, so a script
that forgets ``close()`` still exits without an error on stderr.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np

from dppt.seeding import EXECUTION_NOISE_STREAM, SCENE_LAYOUT_STREAM, pixel_noise_seed
from dppt.sim import arm
from dppt.sim.camera import Camera, pipeline, project
from dppt.sim.execution import STATE_FIELDS, Executor, Schedule
from dppt.sim.worlds import SUBSTEPS, WorldConfig, arm_ids, load_model

TABLE_Z = 0.4  #: table top height (m)
DISTRACTOR_FAMILIES = ("none", "known", "unknown")
#: where unused free bodies go: below the floor, falling freely (no contacts to compute, 40 %
#: faster rollouts than resting on the floor) and out of view
PARK = np.array([-0.8, -0.9, -3.0])
DISTANCE_UNIT = 0.1  #: rewards measure distances in decimetres (docs/design.md §4)
#: object placements (docs/design.md §4): the whole task region, a square of ± half-width
#: around its centre (clipped to the region), or the centre itself. The paper does not say how
#: widely its object was placed; the regime study measures what the spread does.
PLACEMENTS: dict[str, float | None] = {"fixed": 0.0, "pm3cm": 0.03, "pm10cm": 0.10,
                                       "whole_region": None}


@dataclass(frozen=True)
class Scene:
    """One episode's world layout, fully determined by its seed."""

    seed: int
    object_pos: np.ndarray  #: task object base centre (reach: the 2-D target on the table)
    distractors: tuple[tuple[str, tuple[float, float]], ...] = ()  #: (body name, table xy)
    family: str = "none"


@dataclass
class Outcome:
    """Per-episode results of a batch."""

    reward: np.ndarray  #: [B]
    success: np.ndarray  #: [B] bool
    tool_final: np.ndarray  #: [B, 3] tool-frame position at the end of the trajectory
    joints_final: np.ndarray  #: [B, 7]
    velocity_clipped: int = 0
    position_clipped: int = 0
    joint_limit_violations: int = 0  #: physics steps x joints outside their range
    extra: dict = field(default_factory=dict)


@dataclass
class Observation:
    image: np.ndarray  #: 200x200x3 float32, mean-centred (the network input)
    object_pos: np.ndarray  #: ground truth, for evaluation only
    object_pixel: np.ndarray  #: (column, row) of the object's centre in the 200x200 image


def check_choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


class Task:
    """Base class; subclasses set the class attributes and implement ``score``."""

    name: ClassVar[str]
    behaviour: ClassVar[str]  #: which blind controller / VAE serves this task
    region: ClassVar[tuple[float, float, float, float]]  #: object placement (x0, x1, y0, y1)
    home: ClassVar[np.ndarray] = arm.HOME_QPOS
    default_world: ClassVar[str] = "sim"

    def __init__(self, world: str | WorldConfig | None = None, nthread: int | None = None,
                 distance_unit: float = DISTANCE_UNIT, placement: str = "whole_region") -> None:
        world = world if world is not None else self.default_world
        self.placement = check_choice("placement", placement, tuple(PLACEMENTS))
        if isinstance(world, str):
            world = WorldConfig(check_choice("world", world, ("sim", "robot")))
        self.world = world
        self.distance_unit = distance_unit
        self.model = load_model(world)
        self._executor: Executor | None = None
        self._nthread = nthread
        self._camera: Camera | None = None
        self._data = mujoco.MjData(self.model)
        ids = arm_ids(self.model)
        self.arm_qpos, self.arm_dof = ids["qpos"], ids["dof"]
        self.obj_qpos = self.model.joint("object_free").qposadr[0]
        self.ball_qpos = self.model.joint("ball_free").qposadr[0]
        self.tool_sensor = self._sensor_slice("tool_pos")
        self.object_sensor = self._sensor_slice("object_pos")
        self.ball_sensor = self._sensor_slice("ball_pos")

    def use_model(self, model: mujoco.MjModel) -> None:
        """Swap in an extended copy of this task's model (bodies appended, e.g. procedural
        distractors; every original id unchanged). Frees the renderer and the rollout pool,
        which were built for the old model."""
        if model.nbody < self.model.nbody or model.ngeom < self.model.ngeom:
            raise ValueError("use_model needs the task's model with bodies appended, got a "
                             f"model with {model.nbody} bodies (task: {self.model.nbody})")
        self.close()
        self.model = model
        self._data = mujoco.MjData(model)

    # ----------------------------------------------------------------------------- scenes
    def _sensor_slice(self, name: str) -> slice:
        s = self.model.sensor(name)
        return slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))

    def placement_box(self) -> tuple[float, float, float, float]:
        """Where :meth:`sample_object` puts the object: the region, or a square of the
        placement's half-width around the region's centre (within the region)."""
        x0, x1, y0, y1 = self.region
        half = PLACEMENTS[self.placement]
        if half is None:
            return self.region
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        return (max(x0, cx - half), min(x1, cx + half), max(y0, cy - half), min(y1, cy + half))

    def sample_object(self, rng: np.random.Generator) -> np.ndarray:
        """The object's base position, uniform over :meth:`placement_box`. Every placement
        draws the same two numbers, so the rest of a scene (distractors) is the same."""
        x0, x1, y0, y1 = self.placement_box()
        return np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), TABLE_Z])

    def make_scene(self, seed: int, distractors: str = "none") -> Scene:
        """The scene of episode ``seed``: object placement and 1-4 distractors (if any)."""
        check_choice("distractors", distractors, DISTRACTOR_FAMILIES)
        rng = np.random.default_rng([int(seed), SCENE_LAYOUT_STREAM])
        obj = self.sample_object(rng)
        placed: list[tuple[str, tuple[float, float]]] = []
        if distractors != "none":
            names = [f"{distractors}_{i}" for i in range(4)]
            count = int(rng.integers(1, 5))
            for name in rng.permutation(names)[:count]:
                for _ in range(100):  # rejection sampling: keep clear of the object and others
                    xy = (rng.uniform(0.3, 1.6), rng.uniform(-0.4, 0.7))
                    if np.hypot(*(np.subtract(xy, obj[:2]))) > 0.12 and all(
                        np.hypot(*(np.subtract(xy, p))) > 0.1 for _, p in placed
                    ):
                        placed.append((str(name), (float(xy[0]), float(xy[1]))))
                        break
        return Scene(int(seed), obj, tuple(placed), distractors)

    def make_scenes(self, seeds, distractors: str = "none") -> list[Scene]:
        return [self.make_scene(int(s), distractors) for s in np.atleast_1d(seeds)]

    # ------------------------------------------------------------------------ state, render
    def place(self, data: mujoco.MjData, scene: Scene) -> None:
        """Put the arm at home, the object and ball where the scene says, distractors too."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.arm_qpos] = self.home
        data.qpos[self.obj_qpos:self.obj_qpos + 3] = self.object_start(scene)
        data.qpos[self.ball_qpos:self.ball_qpos + 3] = PARK + np.array([0.0, 0.3, -0.035])
        for name in (*(f"{f}_{i}" for f in ("known", "unknown") for i in range(4)), "target"):
            data.mocap_pos[self.model.body(name).mocapid[0]] = [0.0, 0.0, -1.0]
        for name, (x, y) in scene.distractors:
            data.mocap_pos[self.model.body(name).mocapid[0]] = [x, y, TABLE_Z]
        self.place_extra(data, scene)
        mujoco.mj_forward(self.model, data)

    def object_start(self, scene: Scene) -> np.ndarray:
        return scene.object_pos

    def place_extra(self, data: mujoco.MjData, scene: Scene) -> None:
        """Hook for task-specific placement (the ball in the hand for throwing)."""

    def initial_states(self, scenes: list[Scene]) -> np.ndarray:
        out = np.empty((len(scenes), mujoco.mj_stateSize(self.model, STATE_FIELDS)))
        for i, scene in enumerate(scenes):
            self.place(self._data, scene)
            mujoco.mj_getState(self.model, self._data, out[i], STATE_FIELDS)
        return out

    def render(self, scene: Scene, segmentation: bool = False) -> np.ndarray:
        """The 350x550 overhead render of a scene (the central crop of the paper's 640x480 frame):
        RGB uint8, or geom ids (-1: background)."""
        if self._camera is None:
            self._camera = Camera(self.model)
        self.place(self._data, scene)
        return (self._camera.segmentation(self._data) if segmentation
                else self._camera.render(self._data))

    def observe(self, scene: Scene, seed: int | None = None) -> Observation:
        """Render the scene from the overhead camera through the paper's pipeline."""
        rgb = self.render(scene)
        p = self.world.p
        image = pipeline(rgb, noise_std=p.image_noise_std if p else 0.0,
                         seed=pixel_noise_seed(scene.seed) if seed is None else seed)
        centre = self.object_start(scene) + np.array([0.0, 0.0, 0.045])
        return Observation(image, self.object_start(scene).copy(),
                           project(self.model, self._data, centre))

    def close(self) -> None:
        """Free the renderer and the rollout thread pool (idempotent; the task stays usable,
        a later render or execution makes new ones)."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def __enter__(self) -> Task:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------------------- execute
    def schedule(self) -> Schedule:
        return Schedule()

    def execute(self, trajectories: np.ndarray, scenes: Scene | list[Scene],
                noise_seeds=None) -> Outcome:
        """Execute ``[B, 20, 7]`` velocity trajectories (rad/s) in their scenes; score them.

        ``scenes`` is one scene per trajectory (or one for all). The robot world's execution
        noise of episode i is seeded by ``noise_seeds[i]`` (default: the scene's seed), so a
        batch gives exactly what one-by-one execution gives.
        """
        u = arm.validate_trajectories(trajectories)
        scenes = [scenes] * len(u) if isinstance(scenes, Scene) else list(scenes)
        if len(scenes) != len(u):
            raise ValueError(f"scenes must be one Scene or one per trajectory ({len(u)}), "
                             f"got {len(scenes)}")
        seeds = [s.seed for s in scenes] if noise_seeds is None else list(noise_seeds)
        p = self.world.p
        if p is not None and p.execution_noise_std > 0:
            noise = np.stack([np.random.default_rng([int(s), EXECUTION_NOISE_STREAM]).normal(
                0.0, p.execution_noise_std, u.shape[1:]) for s in seeds])
            u = u + noise
        safe, report = arm.safety_layer(u, self.home)
        if self._executor is None:
            self._executor = Executor(self.model, self.world, self._nthread)
        states, sensors = self._executor.run(self.initial_states(scenes), safe, self.schedule())
        q = states[:, :, 1 + self.arm_qpos]  # state = [time, qpos, qvel, act]
        lo, hi = arm.LOWER, arm.UPPER
        violations = int(np.count_nonzero((q < lo) | (q > hi)))
        end = arm.T * SUBSTEPS - 1
        out = Outcome(
            reward=np.zeros(len(u)), success=np.zeros(len(u), bool),
            tool_final=sensors[:, end, self.tool_sensor].copy(),
            joints_final=q[:, end].copy(), velocity_clipped=report.velocity_clipped,
            position_clipped=report.position_clipped, joint_limit_violations=violations)
        self.score(out, sensors, scenes)
        return out

    def score(self, out: Outcome, sensors: np.ndarray, scenes: list[Scene]) -> None:
        raise NotImplementedError

    # ---------------------------------------------------------------------------- rewards
    def distance_reward(self, distance_m: np.ndarray) -> np.ndarray:
        """The paper's continuous reward ``r = 1 - ||p - p*||^(1/2)``, distance in dm."""
        return 1.0 - np.sqrt(np.asarray(distance_m) / self.distance_unit)
