"""Grasping and throwing through the full network (paper Sec. IV-C; docs/design.md §8), at the
tiny profile, run through the stage runner."""

import functools
import json
import shutil

import numpy as np
import pandas as pd
import pytest
import torch

from dppt.algos import make_algorithm, train_policy
from dppt.cli import build_parser, main
from dppt.experiments import robot_tasks as rt
from dppt.experiments.observations import Observer, perception_key, training_batch
from dppt.network import DeepPredictivePolicy
from dppt.policy import GaussianMLPPolicy
from dppt.protocols import make_protocol
from dppt.reproduce import run_stage
from dppt.sim.tasks import make_task

TABLE2 = {"parts": ["table2"], "tasks": ["throw"], "trained_in": ["robot"],
          "perception_variants": ["paper"], "regimes": ["paper"], "policy_searches": ["trpo"]}


@pytest.fixture(scope="module")
def cache(robot_cache):
    return robot_cache


@pytest.fixture(scope="module")
def network(cache):
    from dppt.behavior.model import load_behavior

    behavior, _ = load_behavior("grasp", "tiny", progress=False)
    perception = rt.frozen_perception("paper", "tiny")
    return DeepPredictivePolicy(perception, GaussianMLPPolicy(16, 5, seed=0), behavior)


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def test_network_composes_frozen_layers(network):
    task = make_task("grasp", "robot")
    frozen = _params(network.perception) + _params(network.behavior)
    buffers = [b.clone() for b in network.perception.buffers()]
    policy_before = network.policy.get_flat().copy()
    observer = Observer(network.perception, perception_key("paper", "tiny"))
    stream = functools.partial(training_batch, "grasp", "robot", "whole_region", 0)
    episodes = rt.RobotEpisodes(task, network, observer, stream)
    train_policy(episodes, make_algorithm("trpo", network.policy), 2, 4, seed=1)
    assert episodes.iteration == 2 and [s.seed for s in episodes.scenes] == list(
        stream(1, 4).seeds)  # the scenes of the stream's second iteration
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
    protocol = make_protocol("robot_tasks", "tiny", **TABLE2)
    runs = rt.plan(protocol)
    assert len(runs) == 1
    assert runs[0].behavior_model.behavior == "throw" and runs[0].perception_profile == "tiny"
    a = run_stage("robot_tasks", "tiny", tmp_path / "a", progress=False, **TABLE2)
    assert a.sweep.ran == 1
    shutil.rmtree(cache / "trials")  # the second run recomputes, it does not load the first
    b = run_stage("robot_tasks", "tiny", tmp_path / "b", progress=False, **TABLE2)
    assert b.sweep.ran == 1 and b.sweep.cached == 0
    curves = pd.read_csv(tmp_path / "a" / "curves.csv")
    assert {"task", "seed", "iteration", "mean_reward"} <= set(curves.columns)
    assert len(curves) == protocol.n_iterations
    table = pd.read_csv(tmp_path / "a" / "table2.csv")
    assert {"regime", "task", "distractors", "perception_variant", "mean_reward", "std",
            "n_attempts", "n_seeds"} <= set(table.columns)
    assert set(table.regime) == {"paper"}
    assert sorted(table.distractors) == ["benchmark", "known", "none", "unknown"]
    assert set(table.n_attempts) == {protocol.n_eval}
    paper = table.set_index("distractors").paper
    assert paper[["none", "known", "unknown"]].tolist() == [1.58, 1.58, 0.83]
    assert np.isnan(paper["benchmark"])  # beyond the paper: no paper value
    # the benchmark attempts stand on the same scene seeds (object positions) as the others
    evaluation = pd.read_csv(tmp_path / "a" / "evaluation.csv")
    seeds = evaluation.groupby("distractors").scene_seed.apply(list)
    assert seeds["benchmark"] == seeds["none"] == seeds["unknown"]
    assert (tmp_path / "a" / "fig7_robot_curves.png").stat().st_size > 1000
    assert not (tmp_path / "a" / "diagnosis.csv").exists()  # parts = table2 only
    first, second = (tmp_path / d / "table2.csv" for d in "ab")
    assert first.read_text() == second.read_text()
    assert a.provenance["duration_seconds"] > 0 and b.tables["table2"].equals(a.tables["table2"])
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert config["stage"] == "robot_tasks" and config["reference"] is False
    assert config["protocol"]["tasks"] == ["throw"] and config["changed"]["parts"] == ["table2"]


def test_plan_passes_the_protocol_knobs_to_the_runs():
    protocol = make_protocol("robot_tasks", "tiny", seeds=2, max_kl=0.02, baseline="none",
                             init_std=0.5)
    runs = rt.plan(protocol)
    trpo = [r for r in runs if r.policy_search == "trpo"]
    plus = [r for r in runs if r.policy_search != "trpo"]
    # per regime, task and seed: paper and robust perception trained on the robot, paper
    # trained in sim; each of the two plus searches trained on the robot only
    assert len(trpo) == 2 * 2 * 2 * 3 and len(plus) == 2 * 2 * 2 * 2 * 2
    assert {r.policy_search for r in plus} == {"trpo_replay", "more"}
    assert {(r.perception_variant, r.trained_in) for r in trpo} == {
        ("paper", "robot"), ("robust", "robot"), ("paper", "sim")}
    assert {r.trained_in for r in plus} == {"robot"}
    assert {(r.n_iterations, r.n_attempts, r.n_eval) for r in runs} == {(2, 4, 3)}
    assert {(r.max_kl, r.baseline, r.init_std) for r in trpo} == {(0.02, "none", 0.5)}
    # TRPO's knobs do not reach the plus search (its runs keep their keys), σ₀ does
    assert {(r.max_kl, r.baseline, r.init_std) for r in plus} == {(0.01, "linear", 0.5)}
    assert plus == [r for r in rt.plan(make_protocol("robot_tasks", "tiny", seeds=2,
                                                     init_std=0.5))
                    if r.policy_search != "trpo"]
    assert {r.task: r.behavior_model.behavior for r in runs} == {"grasp": "grasp",
                                                                "throw": "throw"}


def test_bad_arguments_fail_before_work(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"profile must be one of \('paper', 'quick', 'tiny'\)"):
        make_protocol("robot_tasks", "huge")
    with pytest.raises(ValueError, match="tasks must be among"):
        make_protocol("robot_tasks", "tiny", tasks=["juggle"])
    with pytest.raises(ValueError, match="seeds must be .*, got 0"):
        make_protocol("robot_tasks", "tiny", seeds=0)
    with pytest.raises(ValueError, match="trained_in must be among"):
        make_protocol("robot_tasks", "tiny", trained_in=["gazebo"])
    with pytest.raises(ValueError, match="parts must be among"):
        make_protocol("robot_tasks", "tiny", parts=["table3"])
    with pytest.raises(ValueError, match=r"baseline must be .*\('linear', 'none'\)"):
        make_protocol("robot_tasks", "tiny", baseline="value")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['n_seeds'\]"):
        make_protocol("robot_tasks", "tiny", n_seeds=2)
    # through the stage runner and the command lines: an error, and nothing written
    with pytest.raises(ValueError, match="tasks must be among"):
        run_stage("robot_tasks", "tiny", tmp_path / "x", tasks=["juggle"])
    assert main(["robot-tasks", "--profile", "tiny", "--seeds", "0", "--out",
                 str(tmp_path / "o")]) == 2
    assert "seeds must be" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):  # robot-diagnostics runs the diagnosis part, always
        build_parser().parse_args(["robot-diagnostics", "--parts", "table2"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["robot-tasks", "--tasks", "juggle"])


def test_diagnosis_plan_rows_and_reproducibility(cache):
    from dataclasses import replace

    from dppt.experiments import robot_diagnostics as rd

    protocol = make_protocol("robot_tasks", "tiny", seeds=1, tasks=("throw",))
    configs = rd.plan(protocol)
    assert [c.measure for c in configs] == ["behaviour_ceiling", "oracle_trpo", "oracle_trpo"]
    assert [c.n_iterations for c in configs[1:]] == [2, 2 * protocol.diagnosis_budget_factor]
    assert configs[0].n_prior == protocol.diagnosis_n_prior
    assert {c.n_eval for c in configs} == {protocol.diagnosis_n_eval}
    frames = [rd.diagnose(c) for c in configs]
    assert frames[0].detail.str.contains("chosen by robot").tolist() == [True, False]
    assert all(set(f.columns) >= {"task", "measure", "seed", "layer", "mean_reward",
                                  "success_rate"} for f in frames)
    pd.testing.assert_frame_equal(rd.diagnose(configs[1]), frames[1])  # same seed, same row
    assert len(rd.summary(pd.concat(frames))) == 4
    with pytest.raises(ValueError, match="measure must be one of"):
        rd.diagnose(replace(configs[0], measure="guess"))
    with pytest.raises(ValueError, match="diagnosis_budget_factor must be .*, got 0"):
        make_protocol("robot_tasks", "tiny", diagnosis_budget_factor=0)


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


def test_efficiency_runs_score_the_policy_at_every_checkpoint(cache, tmp_path):
    protocol = make_protocol("robot_tasks", "tiny", parts=["efficiency"], tasks=["grasp"])
    runs = rt.efficiency_plan(protocol)
    n = protocol.n_iterations * protocol.efficiency_budget_factor
    assert [r.policy_search for r in runs] == ["trpo", "trpo_replay", "more"]
    assert {(r.n_iterations, r.eval_iterations, r.conditions, r.regime, r.part)
            for r in runs} == {(n, tuple(range(1, n)), ("none",), "whole_region",
                                "efficiency")}
    result = run_stage("robot_tasks", "tiny", tmp_path, progress=False, parts=["efficiency"],
                       tasks=["grasp"])
    curve = pd.read_csv(tmp_path / "efficiency.csv")
    assert list(curve.columns) == ["task", "policy_search", "seed", "attempts", "mean_reward",
                                   "success_rate", "n_eval"]
    per_search = n * protocol.seeds  # every iteration is a checkpoint at tiny scale
    assert len(curve) == 3 * per_search
    assert sorted(curve.attempts.unique()) == [k * protocol.n_attempts for k in range(1, n + 1)]
    assert set(curve.n_eval) == {protocol.efficiency_n_eval}
    summary = pd.read_csv(tmp_path / "efficiency_summary.csv")
    assert list(summary.policy_search) == ["trpo", "trpo_replay", "more"]
    assert set(summary.paper) == {1.13} and set(summary.max_attempts) == {n * 4}
    assert (tmp_path / "efficiency.png").stat().st_size > 1000
    assert not (tmp_path / "table2.csv").exists() and "table2" not in result.tables


def test_attempts_to_paper_is_the_first_budget_whose_seed_mean_reaches_the_score():
    rows = [("grasp", "trpo", seed, attempts, reward)
            for seed, rewards in ((0, (0.2, 1.0, 1.2, 1.3)), (1, (0.4, 1.4, 0.9, 1.5)))
            for attempts, reward in zip((60, 120, 180, 240), rewards, strict=True)]
    rows += [("throw", "trpo", 0, a, 0.5) for a in (60, 120)]
    curve = pd.DataFrame(rows, columns=["task", "policy_search", "seed", "attempts",
                                        "mean_reward"])
    summary = rt.attempts_to_paper(curve).set_index("task")
    grasp, throw = summary.loc["grasp"], summary.loc["throw"]
    assert grasp.attempts_to_paper == 120  # means 0.3, 1.2, 1.05, 1.4 against 1.13
    assert grasp.seeds_reaching == 2 and grasp.median_seed_attempts == 150  # 180 and 120
    assert grasp.at_180 == pytest.approx(1.05) and grasp.best_mean_reward == pytest.approx(1.4)
    assert np.isnan(throw.attempts_to_paper) and throw.seeds_reaching == 0
    assert throw.max_attempts == 120
    # t 95 % over the two seeds: 1.05 ± 12.706 · 0.2121 / √2 at 180, 1.4 ± 12.706 · 0.1 at 240
    assert grasp.at_180_ci_low == pytest.approx(1.05 - 12.706 * 0.15, abs=1e-3)
    assert (grasp.final, grasp.final_ci_high) == pytest.approx((1.4, 1.4 + 12.706 * 0.1),
                                                               abs=1e-3)
    assert np.isnan(throw.final_ci_low)  # one seed: no interval
