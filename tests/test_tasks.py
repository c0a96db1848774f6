"""Tasks (docs/design.md §4): rewards, scripted grasps, ball scoring, determinism, batching, bad
input."""

import numpy as np
import pytest

from dppt.sim import arm
from dppt.sim.execution import Schedule
from dppt.sim.scripted import scripted_grasp
from dppt.sim.tasks import Reach, Throw, discretise, make_task
from dppt.sim.tasks.base import TABLE_Z
from dppt.sim.tasks.throw import CLOSE_RADIUS


# ------------------------------------------------------------------------------- reach reward
def test_reach_reward_formula(tasks):
    task = tasks("reach", "sim")
    target = np.array([0.5, 0.2])
    for d_m, expected in [(0.0, 1.0), (0.01, 1 - np.sqrt(0.1)), (0.1, 0.0), (0.4, -1.0)]:
        tool = target + np.array([d_m, 0.0])
        assert task.reward(tool, target) == pytest.approx(expected)
    # the unit is a parameter: in metres, a 0.1 m miss scores 1 - sqrt(0.1)
    metres = Reach("sim", distance_unit=1.0)
    assert metres.reward(target + [0.1, 0], target) == pytest.approx(1 - np.sqrt(0.1))
    metres.close()


@pytest.mark.parametrize("r, level", [
    (1.0, 1.0), (0.75, 1.0), (0.7499, 0.5), (0.0, 0.5), (-1e-9, -0.5), (-0.7499, -0.5),
    (-0.75, -1.0), (-3.0, -1.0)])
def test_discrete_bins_at_their_edges(r, level):
    assert discretise(np.array([r]))[0] == level


def test_discrete_reward_through_the_task(tasks):
    task = tasks("reach", "sim", reward_type="discrete")
    target = np.array([0.5, 0.2])
    # 0.75 continuous <=> distance 0.0625 dm = 6.25 mm
    assert task.reward(target + [0.006, 0], target) == 1.0
    assert task.reward(target + [0.007, 0], target) == 0.5


# ------------------------------------------------------------------------------------ throw
class DroppedBall(Throw):
    """The throw scene with the ball placed by hand ``offset`` from the object, then let go."""

    def __init__(self, offset, height=0.25):
        super().__init__("sim")
        self.offset, self.height = np.asarray(offset, float), height

    def schedule(self):
        return Schedule(release_at=None, extra_steps=0)

    def place_extra(self, data, scene):
        pos = scene.object_pos + [self.offset[0], self.offset[1], self.height]
        data.qpos[self.ball_qpos:self.ball_qpos + 3] = pos

    def score(self, out, sensors, scenes):  # the ball is free from step 0
        import dppt.sim.tasks.throw as throw

        saved, throw.RELEASE_STEP = throw.RELEASE_STEP, 0
        try:
            super().score(out, sensors, scenes)
        finally:
            throw.RELEASE_STEP = saved


@pytest.mark.parametrize("offset, reward", [
    ((0.0, 0.0), 2.0),  # dropped onto the object: a hit
    ((0.12, 0.0), 1.0),  # lands near it
    ((0.0, CLOSE_RADIUS + 0.25), -1.0)])  # far
def test_ball_placed_by_hand(offset, reward):
    task = DroppedBall(offset)
    scene = task.make_scene(3)
    out = task.execute(np.zeros((1, arm.T, arm.N_JOINTS)), scene)
    task.close()
    assert out.reward[0] == reward
    if reward < 2:
        assert out.extra["landing"][0, 2] == pytest.approx(TABLE_Z + 0.025, abs=0.01)


def test_a_swing_throws_the_ball_onto_the_table(tasks):
    task = tasks("throw", "sim")
    u = np.zeros((1, arm.T, arm.N_JOINTS))
    u[0, 6:10, 3] = 2.5  # elbow extension through the release step
    u[0, 10:13, 3] = -1.0
    out = task.execute(u, task.make_scene(0))
    land = out.extra["landing"][0]
    assert land[2] == pytest.approx(TABLE_Z + 0.025, abs=0.01)
    assert land[0] > 0.6  # thrown forward, well beyond the hand's start


# ------------------------------------------------------------------------------------ grasp
def test_scripted_grasp_succeeds_and_a_miss_fails(tasks, kin):
    task = tasks("grasp", "sim")
    scenes = task.make_scenes(range(6))
    hit = np.stack([scripted_grasp(kin, task.home, s.object_pos) for s in scenes])
    miss = np.stack([scripted_grasp(kin, task.home, s.object_pos, offset=[0.08, 0, 0])
                     for s in scenes])
    out_hit, out_miss = task.execute(hit, scenes), task.execute(miss, scenes)
    assert out_hit.success.mean() >= 5 / 6
    assert np.all(out_hit.reward[out_hit.success] == 2.0)
    assert not out_miss.success.any()
    assert np.all(out_miss.reward < 0.5)  # the reach reward at closing time of an 8 cm miss


# ----------------------------------------------------------------------------- determinism
def test_same_seed_same_outcome_and_batch_equals_one_by_one(tasks, rng):
    task = tasks("grasp", "robot")
    u = arm.random_trajectories(5, rng) * 0.5
    scenes = task.make_scenes([11, 12, 13, 14, 15], distractors="known")
    a, b = task.execute(u, scenes), task.execute(u, scenes)
    np.testing.assert_array_equal(a.reward, b.reward)
    np.testing.assert_array_equal(a.tool_final, b.tool_final)
    singles = [task.execute(u[i:i + 1], scenes[i]) for i in range(5)]
    np.testing.assert_array_equal(np.concatenate([s.tool_final for s in singles]), a.tool_final)
    np.testing.assert_array_equal(np.concatenate([s.reward for s in singles]), a.reward)
    # another noise seed gives another outcome in the robot world
    c = task.execute(u, scenes, noise_seeds=[1, 2, 3, 4, 5])
    assert not np.allclose(c.tool_final, a.tool_final)


def test_scenes_from_seeds(tasks):
    task = tasks("throw", "robot")
    a, b = task.make_scene(5, "unknown"), task.make_scene(5, "unknown")
    np.testing.assert_array_equal(a.object_pos, b.object_pos)
    assert a.distractors == b.distractors and 1 <= len(a.distractors) <= 4
    assert all(name.startswith("unknown_") for name, _ in a.distractors)
    x0, x1, y0, y1 = task.region
    assert x0 <= a.object_pos[0] <= x1 and y0 <= a.object_pos[1] <= y1
    for _, xy in a.distractors:
        assert np.hypot(*(np.subtract(xy, a.object_pos[:2]))) > 0.12
    assert task.make_scene(6).object_pos[0] != a.object_pos[0]


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad, words", [
    (np.zeros((2, 19, 7)), ["trajectories", "[B, 20, 7]"]),
    (np.zeros((2, 20, 6)), ["trajectories", "[B, 20, 7]"]),
    (np.full((1, 20, 7), np.nan), ["trajectories", "NaN"]),
    (np.full((1, 20, 7), np.inf), ["trajectories", "inf"]),
])
def test_bad_trajectories(tasks, bad, words):
    task = tasks("reach", "sim")
    with pytest.raises(ValueError) as err:
        task.execute(bad, task.make_scene(0))
    assert all(w in str(err.value) for w in words)


def test_bad_names():
    with pytest.raises(ValueError, match=r"task must be one of \('reach', 'grasp', 'throw'\)"):
        make_task("juggle")
    with pytest.raises(ValueError, match=r"world must be one of \('sim', 'robot'\)"):
        make_task("reach", "gazebo")
    with pytest.raises(ValueError, match=r"distractors must be one of \('none', 'known'"):
        Reach("sim").make_scene(0, "many")
    with pytest.raises(ValueError, match=r"reward_type must be one of"):
        Reach("sim", reward_type="sparse")


def test_scene_count_must_match(tasks):
    task = tasks("reach", "sim")
    with pytest.raises(ValueError, match="scenes must be one Scene or one per trajectory"):
        task.execute(np.zeros((3, 20, 7)), task.make_scenes([0, 1]))
