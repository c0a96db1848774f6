"""The arm model equals the table of docs/design.md §3; commands are tracked; joints never leave
their ranges."""

import copy

import mujoco
import numpy as np
import pytest

from dppt.sim import arm
from dppt.sim.execution import Executor
from dppt.sim.worlds import arm_ids, load_model

DESIGN_TABLE = {  # joint: (axis, origin, (lower, upper), vmax, effort)
    "shoulder_pan": ("z", (0, 0.188, 0), (-0.7146, 2.2854), 2.088, 30),
    "shoulder_lift": ("y", (0.1, 0, 0), (-0.5236, 1.3963), 2.082, 30),
    "upper_arm_roll": ("x", (0, 0, 0), (-0.8, 3.9), 3.27, 30),
    "elbow_flex": ("y", (0.4, 0, 0), (-2.3213, 0.0), 3.3, 30),
    "forearm_roll": ("x", (0, 0, 0), None, 3.6, 30),
    "wrist_flex": ("y", (0.321, 0, 0), (-2.18, 0.0), 3.078, 10),
    "wrist_roll": ("x", (0, 0, 0), None, 3.6, 10),
}
AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


@pytest.fixture(scope="module")
def model():
    return load_model("sim")


@pytest.mark.parametrize("joint", list(DESIGN_TABLE))
def test_joint_matches_spec(model, joint):
    axis, origin, limits, vmax, effort = DESIGN_TABLE[joint]
    j = model.joint(f"l_{joint}_joint")
    np.testing.assert_allclose(j.axis, AXES[axis])
    np.testing.assert_allclose(model.body_pos[j.bodyid[0]], origin, atol=1e-12)
    i = arm.JOINTS.index(joint)
    if limits is None:
        assert not j.limited[0] and np.isinf(arm.LOWER[i]) and np.isinf(arm.UPPER[i])
    else:
        assert j.limited[0]
        np.testing.assert_allclose(j.range, limits)
        np.testing.assert_allclose((arm.LOWER[i], arm.UPPER[i]), limits)
    assert arm.VMAX[i] == vmax
    act = model.actuator(f"v_{joint}")
    np.testing.assert_allclose(act.forcerange, (-effort, effort))


def test_masses_torso_tool_and_gripper(model):
    for body, mass in arm.LINK_MASSES.items():
        assert model.body(body).mass[0] == pytest.approx(mass)
    torso = model.body("torso_lift_link")
    assert model.body_pos[torso.id][2] == pytest.approx(0.74)
    palm = model.body("l_gripper_palm_link")
    tool = model.site("tool")
    assert tool.bodyid[0] == palm.id
    np.testing.assert_allclose(model.site_pos[tool.id], (0.18, 0, 0))
    opening = sum(-model.joint(f"l_finger_{s}_joint").range[0] for s in "lr")
    assert opening == pytest.approx(0.09)
    ids = arm_ids(model)
    assert np.all(model.body_gravcomp[ids["body"]] == 1.0)  # spring counterbalance in sim


def test_safety_layer_clips_and_counts():
    u = np.zeros((2, arm.T, arm.N_JOINTS))
    u[0, 3, 0] = 10.0  # above the pan joint's limit
    u[1, :, 3] = 3.0  # the elbow driven towards its upper limit (0) for 2 s
    safe, report = arm.safety_layer(u, arm.HOME_QPOS)
    assert safe[0, 3, 0] == pytest.approx(arm.VMAX[0])
    assert report.velocity_clipped == 1
    q_end = arm.HOME_QPOS[3] + safe[1, :, 3].sum() * arm.DT_COMMAND
    assert q_end == pytest.approx(arm.UPPER[3] - arm.SOFT_LIMIT_MARGIN)
    assert report.position_clipped > 0
    assert 0 < report.clipped_fraction < 1


def _free_space_commands(rng, n):
    base = rng.uniform(-0.3, 0.3, (n, 1, arm.N_JOINTS)) * arm.VMAX
    return base * np.sin(np.linspace(0, np.pi, arm.T))[None, :, None]


def test_velocity_tracking_of_held_commands(tasks, rng):
    """In ``sim`` the servos track each held command closely: over the second half of every
    0.1 s hold, the mean absolute velocity error is < 0.03 rad/s and < 10 % of the command."""
    task = tasks("reach", "sim")
    n = 40
    safe, _ = arm.safety_layer(_free_space_commands(rng, n), task.home)
    ex = Executor(task.model, task.world)
    states, _ = ex.run(task.initial_states(task.make_scenes(range(n))), safe, task.schedule())
    ex.close()
    qvel = states[:, :, 1 + task.model.nq + task.arm_dof]
    held = qvel[:, : arm.T * 20].reshape(n, arm.T, 20, arm.N_JOINTS)[:, :, 10:].mean(axis=2)
    err = np.abs(held - safe)
    assert err.mean() < 0.03
    assert err.mean() / np.abs(safe).mean() < 0.10


def test_no_joint_leaves_its_range(tasks, rng):
    """1000 random trajectories, a fifth saturated at twice the velocity limits, in ``robot``."""
    task = tasks("grasp", "robot")
    u = arm.random_trajectories(1000, rng, saturate=0.2)
    out = task.execute(u, task.make_scenes(range(1000)))
    assert out.velocity_clipped > 0  # the saturated ones really were clipped
    assert out.joint_limit_violations == 0
    assert np.all(out.joints_final >= arm.LOWER) and np.all(out.joints_final <= arm.UPPER)


def test_limits_would_be_violated_without_the_safety_margins(tasks, rng):
    """The check above can fail: without limit margins joints do pass their range."""
    task = tasks("grasp", "sim")
    model = copy.copy(task.model)
    model.jnt_margin[:] = 0.0
    u = arm.random_trajectories(200, rng, saturate=0.5)
    ex = Executor(model, task.world)
    states, _ = ex.run(task.initial_states(task.make_scenes(range(200))),
                       np.clip(u, -arm.VMAX, arm.VMAX), task.schedule())
    ex.close()
    q = states[:, :, 1 + task.arm_qpos]
    assert np.count_nonzero((q < arm.LOWER) | (q > arm.UPPER)) > 0


def test_forward_kinematics_at_zero(kin):
    pos, rot = kin.tool_pose(np.zeros(arm.N_JOINTS))
    # torso (-0.05, 0, 0.74) + pan offset + 0.1 + 0.4 + 0.321 + 0.18 along x
    np.testing.assert_allclose(pos, (-0.05 + 0.1 + 0.4 + 0.321 + 0.18, 0.188, 0.74), atol=1e-9)
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-9)


def test_inverse_kinematics_reaches_table_points(kin):
    target = np.array([0.5, 0.2, 0.45])
    q, err = kin.inverse(target)
    assert err < 1e-3
    np.testing.assert_allclose(kin.tool_position(q), target, atol=1e-3)
    assert kin.tool_pose(q)[1][2, 0] < -0.99  # tool x-axis points down
    assert mujoco.mj_version() > 0
