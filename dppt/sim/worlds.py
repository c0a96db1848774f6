"""The two MuJoCo worlds built from one scene description (docs/design.md §2).

``sim`` is the nominal model, the paper's Gazebo: blind-controller trajectories for the behaviour
VAEs are generated here, and the simulated reaching experiment runs here. ``robot`` stands in for
the real PR2: the same scene, perturbed by the named parameters of :class:`RobotPerturbation`
(dynamics, actuation, release timing, sensing). The gap they produce is measured by
``dppt bench`` (``sim_gap_cm``) and must lie in [3, 15] cm at the end effector.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

import mujoco
import numpy as np

from dppt.sim import arm

WORLDS = ("sim", "robot")
SCENE_XML = "pr2_scene.xml"
SUBSTEPS = 20  #: physics steps per 0.1 s command (timestep 5 ms)


@dataclass(frozen=True)
class RobotPerturbation:
    """How the ``robot`` world differs from ``sim``. Every field is a documented, named knob.

    Defaults were chosen so that the same trajectories end 3-15 cm apart (``sim_gap_cm``).
    """

    damping_scale: float = 1.8  #: joint viscous damping multiplied by this
    frictionloss: float = 0.4  #: dry joint friction added to every arm joint (Nm)
    kv_scale: float = 0.6  #: velocity-servo gain multiplied by this (slower tracking)
    command_delay_s: float = 0.02  #: commands reach the servos this late (actuation lag)
    mass_scale: float = 1.12  #: link masses and inertias multiplied by this
    gravcomp: float = 0.92  #: the counterbalance carries this fraction of gravity (sim: 1.0)
    release_delay_s: float = 0.03  #: the gripper releases the ball this late (throw)
    camera_offset_m: tuple[float, float, float] = (0.01, -0.012, 0.015)  #: camera position error
    camera_tilt_rad: float = 0.015  #: extra camera pitch error
    light_scale: float = 0.85  #: scene lights dimmed by this
    image_noise_std: float = 0.02  #: Gaussian pixel noise (on [0, 1] intensities)
    execution_noise_std: float = 0.04  #: per-episode seeded noise on each command (rad/s)


@dataclass(frozen=True)
class WorldConfig:
    """A world: its name and (for ``robot``) its perturbations."""

    name: str = "sim"
    perturbation: RobotPerturbation = field(default_factory=RobotPerturbation)

    def __post_init__(self) -> None:
        if self.name not in WORLDS:
            raise ValueError(f"world must be one of {WORLDS}, got {self.name!r}")

    @property
    def p(self) -> RobotPerturbation | None:
        """The active perturbation (None in ``sim``)."""
        return self.perturbation if self.name == "robot" else None


def scene_xml_path() -> str:
    return str(resources.files("dppt.sim") / "assets" / SCENE_XML)


@lru_cache(maxsize=8)
def _compiled(config: WorldConfig) -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_path(scene_xml_path())
    if config.p is not None:
        perturb(model, config.p)
    return model


def load_model(world: str | WorldConfig = "sim") -> mujoco.MjModel:
    """A fresh copy of the compiled model of ``world`` (``sim`` or ``robot``)."""
    config = world if isinstance(world, WorldConfig) else WorldConfig(name=world)
    return _copy_model(_compiled(config))


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.copy(model)


def arm_ids(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Indices of the arm's joints in qpos/qvel/dof and of its bodies."""
    jnt = np.array([model.joint(n).id for n in arm.JOINT_NAMES])
    return {"jnt": jnt, "qpos": model.jnt_qposadr[jnt], "dof": model.jnt_dofadr[jnt],
            "body": np.array([model.body(n).id for n in arm.LINK_MASSES])}


def perturb(model: mujoco.MjModel, p: RobotPerturbation) -> None:
    """Apply the robot-world perturbations to a compiled model in place (docs/design.md §2)."""
    ids = arm_ids(model)
    dof, body = ids["dof"], ids["body"]
    model.dof_damping[dof] *= p.damping_scale
    model.dof_frictionloss[dof] += p.frictionloss
    model.body_mass[body] *= p.mass_scale
    model.body_inertia[body] *= p.mass_scale
    model.body_gravcomp[body] = p.gravcomp
    fingers = [model.body(n).id for n in ("l_finger_l", "l_finger_r")]
    model.body_gravcomp[fingers] = p.gravcomp
    for i in range(arm.N_JOINTS):
        # velocity actuator: force = kv * (ctrl - qvel) -> gainprm[0] = kv, biasprm[2] = -kv
        model.actuator_gainprm[i, 0] *= p.kv_scale
        model.actuator_biasprm[i, 2] *= p.kv_scale
    cam = model.camera("overhead").id
    model.cam_pos[cam] += np.asarray(p.camera_offset_m)
    tilt = np.zeros(4)
    mujoco.mju_axisAngle2Quat(tilt, np.array([1.0, 0.0, 0.0]), p.camera_tilt_rad)
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, model.cam_quat[cam].copy(), tilt)
    model.cam_quat[cam] = quat
    model.light_diffuse[:] *= p.light_scale
    model.vis.headlight.diffuse[:] = np.asarray(model.vis.headlight.diffuse) * p.light_scale
    model.vis.headlight.ambient[:] = np.asarray(model.vis.headlight.ambient) * p.light_scale


def with_perturbation(**changes: float) -> WorldConfig:
    """A ``robot`` world config with some perturbation fields changed (for ablations)."""
    return WorldConfig("robot", dataclasses.replace(RobotPerturbation(), **changes))
