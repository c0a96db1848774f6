"""Grasping and throwing through the full network (issue 7), at the tiny profile."""

import numpy as np
import pandas as pd
import pytest
import torch

pytest.importorskip("dppt.perception.cli", reason="the perception training stage is not built")

from dppt.algos import make_algorithm
from dppt.experiments import robot_tasks as rt
from dppt.network import DeepPredictivePolicy
from dppt.policy import GaussianMLPPolicy, train_policy
from dppt.sim.tasks import make_task


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(path))
        rt.load_perception.cache_clear()
        yield path
        rt.load_perception.cache_clear()


@pytest.fixture(scope="module")
def network(cache):
    from dppt.behavior.model import load_behavior

    behavior, _ = load_behavior("grasp", "tiny", progress=False)
    perception = rt.load_perception("paper", "tiny")
    return DeepPredictivePolicy(perception, GaussianMLPPolicy(16, 5, seed=0), behavior)


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def test_network_composes_frozen_layers(network):
    task = make_task("grasp", "robot")
    frozen = _params(network.perception) + _params(network.behavior)
    buffers = [b.clone() for b in network.perception.buffers()]
    policy_before = network.policy.get_flat().copy()
    episodes = rt.RobotEpisodes(task, network)
    train_policy(episodes, make_algorithm("trpo", network.policy), 2, 4, seed=1)
    after = _params(network.perception) + _params(network.behavior)
    assert all(torch.equal(a, b) for a, b in zip(frozen, after, strict=True))
    assert all(torch.equal(a, b) for a, b in
               zip(buffers, network.perception.buffers(), strict=True))  # batch-norm stats
    assert not np.array_equal(policy_before, network.policy.get_flat())  # only π' learned
    assert not any(p.requires_grad for p in network.perception.parameters())
    # image -> [20, 7] trajectory through the three layers
    obs = task.observe(task.make_scene(3))
    u = network(obs.image[None], deterministic=True)
    assert u.shape == (1, 20, 7)
    s = network.states(obs.image[None])
    assert s.shape == (1, 16) and np.all(np.abs(s) <= 1)
    np.testing.assert_allclose(u, network.trajectories(network.policy.mean_action(s)))
    task.close()


def test_deterministic_switch_uses_the_mean_action(network):
    s = np.random.default_rng(0).uniform(-1, 1, (4, 16))
    np.testing.assert_array_equal(network.actions(s, deterministic=True),
                                  network.policy.mean_action(s))
    rng = np.random.default_rng(1)
    assert not np.allclose(network.actions(s, rng=rng), network.policy.mean_action(s))


def test_tiny_protocol_writes_documented_columns_and_is_reproducible(cache, tmp_path):
    runs = rt.plan("tiny", tasks=["throw"], trained_in=["robot"], perception_variants=["paper"])
    assert len(runs) == 1
    a = rt.run_all(runs, tmp_path / "a", "tiny", progress=False)
    b = rt.run_all(runs, tmp_path / "b", "tiny", progress=False)
    curves = pd.read_csv(tmp_path / "a" / "curves.csv")
    assert {"task", "seed", "iteration", "mean_reward"} <= set(curves.columns)
    assert len(curves) == rt.PROFILES["tiny"].n_iterations
    table = pd.read_csv(tmp_path / "a" / "table2.csv")
    assert {"task", "distractors", "perception_variant", "mean_reward", "std", "n_attempts",
            "n_seeds"} <= set(table.columns)
    assert sorted(table.distractors) == ["known", "none", "unknown"]
    assert set(table.n_attempts) == {rt.PROFILES["tiny"].n_eval}
    assert table.paper.tolist() == [1.58, 1.58, 0.83]
    assert (tmp_path / "a" / "fig6.png").stat().st_size > 1000
    first, second = (tmp_path / d / "table2.csv" for d in "ab")
    assert first.read_text() == second.read_text()
    assert a["provenance"]["duration_seconds"] > 0 and b["table2"].equals(a["table2"])


def test_bad_arguments_fail_before_work():
    with pytest.raises(ValueError, match=r"profile must be one of \('tiny', 'quick', 'paper'\)"):
        rt.plan("huge")
    with pytest.raises(ValueError, match="tasks must be among"):
        rt.plan("tiny", tasks=["juggle"])
    with pytest.raises(ValueError, match="seeds must be a positive integer"):
        rt.plan("tiny", seeds=0)
    with pytest.raises(ValueError, match="trained_in must be among"):
        rt.plan("tiny", trained_in=["gazebo"])


def test_diagnosis_plan_rows_and_reproducibility(cache):
    from dataclasses import replace

    from dppt.experiments import robot_diagnostics as rd

    configs = rd.plan("tiny", seeds=1, tasks=("throw",))
    assert [c.measure for c in configs] == ["behaviour_ceiling", "oracle_trpo", "oracle_trpo"]
    assert [c.n_iterations for c in configs[1:]] == [2, 2 * rd.BUDGET_FACTOR]
    frames = [rd.diagnose(c) for c in configs]
    assert frames[0].detail.str.contains("chosen by robot").tolist() == [True, False]
    assert all(set(f.columns) >= {"task", "measure", "seed", "layer", "mean_reward",
                                  "success_rate"} for f in frames)
    pd.testing.assert_frame_equal(rd.diagnose(configs[1]), frames[1])  # same seed, same row
    assert len(rd.summary(pd.concat(frames))) == 4
    with pytest.raises(ValueError, match="measure must be one of"):
        rd.diagnose(replace(configs[0], measure="guess"))
    with pytest.raises(ValueError, match="profile must be one of"):
        rd.plan("huge")


def test_behaviour_ceiling_choice_aims_at_the_object(cache):
    """Chosen from sim executions, the chosen throws land nearer the object than unchosen ones."""
    from dppt.behavior.model import load_behavior
    from dppt.behavior.vae import decode
    from dppt.experiments import robot_diagnostics as rd

    sim = make_task("throw", "sim")
    vae, _ = load_behavior("throw", "tiny", progress=False)
    u = decode(vae, np.random.default_rng(0).standard_normal((40, 5)))
    scenes = sim.make_scenes(range(6))
    acted, aims = rd._acted_points(sim, u), rd._aim_points(sim, scenes)
    best = np.linalg.norm(acted[None] - aims[:, None], axis=2).argmin(axis=1)
    chosen = sim.execute(u[best], scenes).extra["landing_distance_m"]
    unchosen = sim.execute(u[:6], scenes).extra["landing_distance_m"]
    sim.close()
    assert np.median(chosen) < 0.5 * np.median(unchosen)
