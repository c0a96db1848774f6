"""The regime study's knobs and stage (docs/design.md §4, §8) at tiny scale: object placement,
distinct training targets, step size, baseline and initial std each reach the code they name,
and the regime map's tables have their documented columns."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from dppt.experiments import reaching, regimes
from dppt.experiments import robot_tasks as rt
from dppt.experiments.reach_episodes import ReachEpisodes, trial_targets
from dppt.protocols import PLACEMENTS, make_protocol
from dppt.reproduce import run_stage
from dppt.sim.tasks import PLACEMENTS as TASK_PLACEMENTS
from dppt.sim.tasks import make_task


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(path))
        rt.frozen_perception.cache_clear()
        reaching._behavior.cache_clear()
        yield path
        rt.frozen_perception.cache_clear()
        reaching._behavior.cache_clear()


def test_protocol_names_the_task_placements():
    assert PLACEMENTS == tuple(TASK_PLACEMENTS)


@pytest.mark.parametrize("name", ["grasp", "throw"])
def test_placements_put_the_object_where_they_say(name):
    tasks = {p: make_task(name, placement=p) for p in PLACEMENTS}
    scenes = {p: t.make_scenes(range(60), "known") for p, t in tasks.items()}
    x0, x1, y0, y1 = tasks["fixed"].region
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    fixed = np.stack([s.object_pos[:2] for s in scenes["fixed"]])
    assert np.all(fixed == centre)  # every object at one position: the region's centre
    for placement, half in (("pm3cm", 0.03), ("pm10cm", 0.10)):
        xy = np.stack([s.object_pos[:2] for s in scenes[placement]])
        assert np.all(np.abs(xy - centre) <= half + 1e-12)
        assert np.all(xy >= [x0, y0]) and np.all(xy <= [x1, y1])
        assert xy.std(axis=0).min() > half / 4  # spread over the square, not stuck
    whole = np.stack([s.object_pos[:2] for s in scenes["whole_region"]])
    default = np.stack([s.object_pos[:2] for s in make_task(name).make_scenes(range(60))])
    assert np.array_equal(whole, default)  # today's placement is the default, unchanged
    assert whole[:, 0].max() - whole[:, 0].min() > 0.5 * (x1 - x0)
    # the distractors' draws do not depend on the placement (common random numbers), and
    # keep clear of the object
    for s in scenes["fixed"]:
        assert all(np.hypot(*(np.subtract(xy, s.object_pos[:2]))) > 0.12
                   for _, xy in s.distractors)
    counts = {p: [len(s.distractors) for s in v] for p, v in scenes.items()}
    assert len({tuple(c) for c in counts.values()}) == 1
    with pytest.raises(ValueError, match="placement must be one of"):
        make_task(name, placement="anywhere")


def _run(**changes):
    protocol = make_protocol("robot_tasks", "tiny", tasks=["grasp"], perception_variants=["paper"],
                             trained_in=["robot"], regimes=["whole_region"])
    config = replace(rt.plan(protocol)[0], **changes)
    return rt.run(config)


def test_each_robot_knob_changes_the_result():
    base = _run()
    for changes, column in (({"placement": "fixed"}, None), ({"max_kl": 0.05}, "kl"),
                            ({"baseline": "none"}, "policy_std"),
                            ({"init_std": 0.5}, "policy_std")):
        other = _run(**changes)
        if column is None:
            assert not np.array_equal(other.evaluation.reward, base.evaluation.reward), changes
        else:
            assert not np.allclose(other.curves[column], base.curves[column]), changes
    same = _run()
    assert same.evaluation.equals(base.evaluation) and same.curves.equals(base.curves)


def test_paper_regime_runs_use_the_paper_placement():
    protocol = make_protocol("robot_tasks", "tiny", paper_placement="pm10cm")
    runs = rt.plan(protocol)
    assert {(r.regime, r.placement) for r in runs} == {("whole_region", "whole_region"),
                                                       ("paper", "pm10cm")}
    assert len(runs) == 2 * len(rt.plan(make_protocol("robot_tasks", "tiny",
                                                      regimes=["paper"])))


@pytest.mark.parametrize("knobs", [{"max_kl": 0.05}, {"baseline": "none"}, {"init_std": 0.5}])
def test_each_reaching_knob_changes_the_result(knobs):
    run = {"algorithms": ["trpo"], "variants": ["faithful"], "reward_types": ["continuous"],
           "trials": 1}
    default, = reaching.plan(make_protocol("reaching", "tiny", **run))
    changed, = reaching.plan(make_protocol("reaching", "tiny", **run, **knobs))
    a, b = reaching.run_trial(default), reaching.run_trial(changed)
    assert not np.allclose(a.curves.policy_std, b.curves.policy_std), knobs
    assert not np.allclose(a.evaluation.mean_reward, b.evaluation.mean_reward), knobs


def test_training_targets_knob_reaches_the_trials():
    knobs = {"algorithms": ["trpo"], "variants": ["faithful"], "reward_types": ["continuous"],
             "trials": 1}
    default = run_stage("reaching", "tiny", None, progress=False, **knobs)
    one = run_stage("reaching", "tiny", None, progress=False, training_targets=1, **knobs)
    novel = {name: out.tables["evaluation"].query("targets == 'novel'")
             for name, out in (("default", default), ("one", one))}
    assert not np.allclose(novel["one"].mean_reward, novel["default"].mean_reward)
    assert set(one.tables["curves"].iteration) == set(default.tables["curves"].iteration)
    # one distinct target: every episode of an iteration runs it
    episodes = ReachEpisodes(None, trial_targets(0, 0, 4)[0][:1], "continuous", lambda a: a)
    assert set(episodes.order(4, np.random.default_rng(0))) == {0}
    with pytest.raises(ValueError, match=r"training_targets must be between 1 and n_targets"):
        reaching.plan(make_protocol("reaching", "tiny", training_targets=5))


def test_regime_stage_writes_the_documented_tables(tmp_path):
    knobs = {"tasks": ["grasp"], "placements": ["fixed", "whole_region"]}
    out = run_stage("regimes", "tiny", tmp_path, progress=False, **knobs)
    protocol = make_protocol("regimes", "tiny", **knobs)
    robot = pd.read_csv(tmp_path / "robot.csv")
    assert list(robot.columns) == regimes.ROBOT_COLUMNS
    sizes = make_protocol("robot_tasks", "tiny")
    budgets = [f * sizes.n_iterations * sizes.n_attempts for f in protocol.budget_factors]
    assert sorted(set(robot.attempts)) == budgets
    assert len(robot) == 2 * len(budgets) * len(protocol.max_kls) * protocol.seeds
    assert set(robot.placement) == {"fixed", "whole_region"}
    assert (robot.mean_reward <= 2).all() and robot.success_rate.between(0, 1).all()
    reach = pd.read_csv(tmp_path / "reaching.csv")
    assert list(reach.columns) == regimes.REACHING_COLUMNS
    assert len(reach) == (len(protocol.training_targets) * len(protocol.max_kls)
                          * protocol.reaching_trials)
    assert sorted(set(reach.n_targets)) == sorted(protocol.training_targets)
    for name in ("robot_heatmap.png", "reaching_heatmap.png"):
        assert (tmp_path / name).stat().st_size > 5000
    assert "grasping" in (tmp_path / "reading.md").read_text()
    # the smallest budget of the long run equals a run of that length (the same run, read early)
    cell = out.sweep.trials[0].config
    short = rt.run(replace(cell, n_iterations=sizes.n_iterations, eval_iterations=()))
    table = out.tables["robot"]
    first = table[(table.placement == cell.placement) & (table.max_kl == cell.max_kl)
                  & (table.attempts == budgets[0])]
    assert short.evaluation.reward.mean() == pytest.approx(first.mean_reward.iloc[0], abs=1e-12)


def test_map_cells_and_reading_rest_on_t_intervals():
    rows = [{"task": "grasp", "placement": p, "attempts": 180, "max_kl": 0.01, "seed": s,
             "mean_reward": m + d, "success_rate": 0.5}
            for p, m in (("fixed", 1.8), ("pm3cm", 1.1), ("whole_region", 0.4))
            for s, d in enumerate((-0.1, 0.0, 0.1))]
    cells = regimes.cells(pd.DataFrame(rows)).set_index("placement")
    half = 4.3027 * 0.1 / np.sqrt(3)  # t(0.975, 2) · s / √3
    assert cells.loc["fixed", "ci_low"] == pytest.approx(1.8 - half, abs=1e-3)
    assert (cells.seeds == 3).all()
    text = regimes.reading(pd.DataFrame(rows), None)
    # against the paper's 1.13: fixed lies above, ±3 cm across, the whole region below
    assert "by their interval: 1 above, 1 across, 1 below" in text
    assert f"fixed 1.80 [{1.8 - half:.2f}, {1.8 + half:.2f}]" in text
