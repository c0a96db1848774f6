"""The simulated reaching protocol (paper Sec. IV-B; docs/design.md §8) at tiny scale, run through
the stage runner: outputs, evaluation, seeds, caching and errors."""

import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest

from dppt.behavior.model import behavior_model
from dppt.cli import main
from dppt.experiments import reaching
from dppt.experiments.reach_episodes import (
    NOVEL_MIN_DISTANCE,
    ReachEpisodes,
    normalise,
    trial_targets,
)
from dppt.experiments.reaching import TrialConfig, plan, run_trial
from dppt.policy import GaussianMLPPolicy
from dppt.protocols import make_protocol, protocol_hash
from dppt.reproduce import run_stage
from dppt.sim.tasks import Reach
from dppt.stats import difference_half_width, t_interval

#: the tiny profile's reaching sizes: 2 trials x 2 iterations x 4 episodes, 4 targets
RUN = {"algorithms": ["trpo", "cem"], "variants": ["faithful", "no_behavior"]}
TINY_GRASP = behavior_model("grasp", "tiny")


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Every model and trial of this module is cached under a temporary folder."""
    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(path))
        reaching._behavior.cache_clear()
        yield path
        reaching._behavior.cache_clear()


def reach(out, **knobs):
    return run_stage("reaching", "tiny", out, progress=False, **{**RUN, **knobs})


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reaching")
    return out, reach(out)


def test_protocol_writes_the_documented_columns(tiny_run):
    out, result = tiny_run
    names = {"curves.csv", "evaluation.csv", "table1.csv", "table1.md", "provenance.json",
             "references.csv", "targets.csv", "fig6_reaching_curves.png",
             "fig6_reaching_curves_all_variants.png", "config.json"}
    assert names <= {p.name for p in out.iterdir()}
    assert result.out == out
    assert set(result.tables) == {"table1", "curves", "evaluation", "references", "targets"}
    curves = pd.read_csv(out / "curves.csv")
    assert {"algorithm", "variant", "reward_type", "trial", "iteration", "mean_reward",
            "episodes", "velocity_clipped", "position_clipped"} <= set(curves.columns)
    # (trpo, cem) faithful + trpo no_behavior, x 2 rewards x 2 trials x 2 iterations
    assert len(curves) == 3 * 2 * 2 * 2
    assert set(curves.variant) == {"faithful", "no_behavior"}
    assert sorted(curves.iteration.unique()) == [0, 1]
    assert sorted(curves.episodes.unique()) == [4, 8]
    for reward_type in ("continuous", "discrete"):
        rows = curves[curves.reward_type == reward_type]
        np.testing.assert_allclose(rows.mean_reward, rows[f"mean_{reward_type}"])

    table = pd.read_csv(out / "table1.csv")
    assert list(table.columns[:9]) == ["algorithm", "variant", "reward_type", "targets",
                                       "eval_reward", "mean_reward", "ci_low", "ci_high",
                                       "n_trials"]
    assert "paper" in table
    assert set(table.targets) == {"training", "novel"}
    assert (table.n_trials == 2).all()
    assert (table.ci_low <= table.mean_reward + 1e-9).all()
    assert (table.mean_reward <= table.ci_high + 1e-9).all()
    trpo = table[(table.algorithm == "trpo") & (table.variant == "faithful")
                 & (table.eval_reward == table.reward_type)].set_index(["targets", "reward_type"])
    assert trpo.loc[("training", "continuous"), "paper"] == 0.57
    assert trpo.loc[("novel", "discrete"), "paper"] == 0.50
    assert table[table.variant == "no_behavior"].paper.isna().all()
    np.testing.assert_allclose(result.tables["table1"].mean_reward, table.mean_reward, atol=1e-5)

    prov = json.loads((out / "provenance.json").read_text())
    assert {"git_commit", "profile", "seed", "trial_seeds", "duration_seconds", "machine",
            "behavior", "protocol", "protocol_hash"} <= set(prov)
    # the hardware that decides the floats: CPU model, ISA level, native bf16 and precision
    assert {"cpu_model", "cpu_capability", "bf16_native"} <= set(prov["machine"])
    assert prov["hardware"]["precision"] in ("float32", "bf16")
    assert prov["profile"] == "tiny" and prov["sizes"]["trials"] == 2
    assert prov["behavior"]["checkpoint"].startswith("vae-grasp-")
    assert prov["protocol"]["algorithms"] == ["trpo", "cem"]
    # table1.md: the README's view, the paper's value beside each of ours
    cell = r" \| -?\d\.\d\d \[-?\d\.\d\d, -?\d\.\d\d\] \| "
    paper = cell.join(["0.57", "0.50", "0.55", "0.50"])
    assert re.search(r"\| TRPO" + cell + paper + r" \|", (out / "table1.md").read_text())

    # config.json: the protocol that ran, its hash and what differs from the paper's
    config = json.loads((out / "config.json").read_text())
    protocol = make_protocol("reaching", "tiny", **RUN)
    assert config["stage"] == "reaching" and config["reference"] is False
    assert config["hash"] == prov["protocol_hash"] == protocol_hash(protocol)
    assert config["protocol"]["profile"] == "tiny"  # "changed": relative to the profile's
    assert config["changed"]["variants"] == ["faithful", "no_behavior"]
    assert "trials" not in config["changed"] and "max_kl" not in config["changed"]
    assert config["protocol"] == prov["protocol"]

    refs = pd.read_csv(out / "references.csv")
    assert set(refs.reference) == {"initial_policy", "decoder_ceiling"}
    assert len(refs) == 2 * 2 * 2 * 2  # references x trials x target sets x eval rewards
    by_reference = refs[refs.eval_reward == "continuous"].groupby("reference").mean_reward.mean()
    assert by_reference["decoder_ceiling"] > by_reference["initial_policy"]  # best of 50 vs g_b(0)
    targets = pd.read_csv(out / "targets.csv")
    assert len(targets) == 2 * 2 * 4 and set(targets.targets) == {"training", "novel"}


def test_same_seed_gives_an_identical_table1(tiny_run, cache, tmp_path):
    out, first_run = tiny_run
    # a repeated protocol loads its finished trials...
    loaded = reach(tmp_path / "loaded")
    assert loaded.sweep.ran == 0 and loaded.sweep.cached == len(first_run.sweep.trials)
    assert (tmp_path / "loaded" / "table1.csv").read_bytes() == (out / "table1.csv").read_bytes()
    # ...and recomputed from scratch it gives the same bytes
    shutil.rmtree(cache / "trials")
    again = reach(tmp_path / "again")
    assert again.sweep.cached == 0 and again.sweep.ran == len(first_run.sweep.trials)
    assert (tmp_path / "again" / "table1.csv").read_bytes() == (out / "table1.csv").read_bytes()
    assert ((tmp_path / "again" / "curves.csv").read_bytes()
            == (out / "curves.csv").read_bytes())
    other = reach(tmp_path / "other", variants=["faithful"], algorithms=["trpo"], seed=1)
    first = pd.read_csv(out / "table1.csv")
    first = first[(first.algorithm == "trpo") & (first.variant == "faithful")]
    assert not np.allclose(first.mean_reward, other.tables["table1"].mean_reward)


def test_targets_are_seeded_in_the_region_and_novel_ones_are_disjoint():
    training, novel = trial_targets(0, 0, 25)
    again, _ = trial_targets(0, 0, 25)
    other, _ = trial_targets(0, 1, 25)
    assert np.array_equal(training, again) and not np.allclose(training, other)
    gaps = np.linalg.norm(training[:, None, :2] - novel[None, :, :2], axis=-1)
    assert gaps.min() >= NOVEL_MIN_DISTANCE
    x0, x1, y0, y1 = Reach.region
    for t in (training, novel):
        assert ((t[:, 0] >= x0) & (t[:, 0] <= x1) & (t[:, 1] >= y0) & (t[:, 1] <= y1)).all()
    states = normalise(np.array([[x0, y0], [x1, y1], [(x0 + x1) / 2, (y0 + y1) / 2]]))
    np.testing.assert_allclose(states, [[-1, -1], [1, 1], [0, 0]], atol=1e-12)


def test_every_iteration_runs_each_training_target_once():
    episodes = ReachEpisodes(None, trial_targets(0, 0, 6)[0], "continuous", lambda a: a)
    rng = np.random.default_rng(0)
    assert sorted(episodes.order(6, rng)) == list(range(6))
    assert np.bincount(episodes.order(12, rng)).tolist() == [2] * 6


def test_deterministic_evaluation_uses_the_mean_action_on_the_stated_targets(monkeypatch):
    config = TrialConfig("trpo", "faithful", "continuous", trial=1, n_iterations=1,
                         n_episodes=4, n_targets=4, behavior=TINY_GRASP)
    calls = []
    real_evaluate = reaching.evaluate

    def spy(act, episodes):
        frame = real_evaluate(act, episodes)
        calls.append((act, episodes.targets.copy(), frame))
        return frame

    monkeypatch.setattr(reaching, "evaluate", spy)
    result = run_trial(config)
    training, novel = trial_targets(0, 1, 4)
    assert [c[1].tolist() for c in calls] == [training.tolist(), novel.tolist()]
    act = calls[0][0]
    assert isinstance(act.__self__, GaussianMLPPolicy)
    assert act.__func__ is GaussianMLPPolicy.mean_action
    policy = act.__self__
    assert policy.std().min() > 0.5  # a stochastic policy, evaluated by its mean

    # the recorded rewards are those of g_b(μ(s)) executed on those targets, both reward types
    to_trajectory = reaching.trajectory_map(config)
    episodes = ReachEpisodes(reaching._task(), novel, "continuous", to_trajectory)
    with reaching.torch_threads(1):  # as run_trial: float32 g_b sums depend on the threads
        out = episodes.run(np.arange(4), policy.mean_action(normalise(novel)))
    rows = result.evaluation.set_index(["targets", "eval_reward"])
    assert rows.loc[("novel", "continuous"), "mean_reward"] == pytest.approx(
        out.extra["continuous"].mean(), abs=1e-12)
    assert rows.loc[("novel", "discrete"), "mean_reward"] == pytest.approx(
        out.extra["discrete"].mean(), abs=1e-12)
    sampled = episodes.run(np.arange(4), policy.sample(normalise(novel),
                                                       np.random.default_rng(0)))
    assert not np.allclose(sampled.extra["continuous"], out.extra["continuous"])


def test_the_ablation_acts_in_the_scaled_140d_trajectory_space():
    config = TrialConfig("trpo", "no_behavior", "continuous", 0, behavior=TINY_GRASP)
    vae, key = reaching._behavior(TINY_GRASP)
    assert key.startswith("vae-grasp-")
    u = reaching.trajectory_map(config)(np.ones((3, 140)))
    assert u.shape == (3, 20, 7)
    np.testing.assert_allclose(u[0, 5], vae.scale.double().numpy())


def test_plan_passes_the_protocol_knobs_to_the_trials():
    configs = plan(make_protocol("reaching", "tiny", algorithms=["trpo", "vpg", "reps"],
                                 variants=["faithful", "corrected"], max_kl=0.02,
                                 baseline="none", init_std=0.5, reps_ridge=2.0))
    kwargs = {(c.algorithm, c.variant): dict(c.algo_kwargs) for c in configs}
    assert kwargs[("trpo", "faithful")] == {"max_kl": 0.02, "baseline": "none"}
    assert kwargs[("vpg", "faithful")] == {"learning_rate": 1e-3, "baseline": "none"}
    assert kwargs[("reps", "faithful")] == {}
    assert kwargs[("reps", "corrected")]["ridge"] == 2.0
    assert all(c.init_std == 0.5 and c.behavior == TINY_GRASP for c in configs)
    assert {(c.n_iterations, c.n_episodes, c.n_targets) for c in configs} == {(2, 4, 4)}


def test_t_interval():
    assert t_interval(np.full(3, 0.2)) == pytest.approx((0.2, 0.2))
    assert np.isnan(t_interval([0.3])).all()
    # mean ± t(0.975, 3) · s/√4 with s = 1.291 for (0, 1, 2, 3): 1.5 ± 2.054
    assert t_interval([0.0, 1.0, 2.0, 3.0]) == pytest.approx((1.5 - 2.0543, 1.5 + 2.0543),
                                                           abs=1e-3)
    # at n = 3 it covers a normal mean about 95 % of the time (a percentile bootstrap of three
    # means covers about 75 %, of ten about 90 %)
    rng = np.random.default_rng(0)
    draws = rng.normal(0.0, 1.0, (4000, 3))
    covered = np.mean([low <= 0.0 <= high for low, high in map(t_interval, draws)])
    assert 0.93 < covered < 0.97
    assert difference_half_width(0.3, 0.4) == pytest.approx(0.5)


def test_bad_arguments_raise_before_any_work(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"profile must be one of \('paper', 'quick', 'tiny'\)"):
        make_protocol("reaching", "huge")
    with pytest.raises(ValueError, match=r"algorithms must be among \('trpo', 'vpg', 'reps'"):
        make_protocol("reaching", "tiny", algorithms=["ppo"])
    with pytest.raises(ValueError, match=r"variants must be among \('faithful', 'corrected'"):
        make_protocol("reaching", "tiny", variants="fancy")
    with pytest.raises(ValueError, match="reward_types must be among"):
        make_protocol("reaching", "tiny", reward_types=["sparse"])
    with pytest.raises(ValueError, match="trials must be .*, got 0"):
        make_protocol("reaching", "tiny", trials=0)
    with pytest.raises(ValueError, match="n_episodes must be .*, got -3"):
        make_protocol("reaching", "tiny", n_episodes=-3)
    with pytest.raises(ValueError, match="seed must be .*, got -1"):
        make_protocol("reaching", "tiny", seed=-1)
    with pytest.raises(ValueError, match="max_kl must be .*float.*, got 'big'"):
        make_protocol("reaching", "tiny", max_kl="big")
    with pytest.raises(ValueError, match=r"baseline must be .*\('linear', 'none'\), got 'mean'"):
        make_protocol("reaching", "tiny", baseline="mean")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['max_kll'\].*max_kl"):
        make_protocol("reaching", "tiny", max_kll=0.1)
    with pytest.raises(ValueError, match="no .algorithm, variant. pair"):
        plan(make_protocol("reaching", "tiny", algorithms=["vpg"], variants=["corrected"]))
    # through the stage runner and the command line: an error, and nothing written
    assert main(["reaching", "--profile", "tiny", "--trials", "-1", "--out",
                 str(tmp_path / "o")]) == 2
    assert "trials must be" in capsys.readouterr().err
    with pytest.raises(ValueError, match="algorithms must be among"):
        run_stage("reaching", "tiny", tmp_path / "x", algorithms="trpo,sac")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['max_kll'\]"):
        run_stage("reaching", "tiny", tmp_path / "y", max_kll=0.1)
    with pytest.raises(ValueError, match="no .algorithm, variant. pair"):
        run_stage("reaching", "tiny", tmp_path / "z", algorithms=["vpg"], variants=["corrected"])
    assert not any((tmp_path / d).exists() for d in "oxyz")
    configs = plan(make_protocol("reaching", "tiny", algorithms="trpo,reps",
                                 variants=["corrected", "faithful"]))
    assert {(c.algorithm, c.variant) for c in configs} == {
        ("trpo", "faithful"), ("reps", "faithful"), ("reps", "corrected")}
    assert len(configs) == 3 * 2 * 2


def test_peer_rows_are_skipped_with_a_message_when_not_installed(monkeypatch, tmp_path):
    monkeypatch.setattr(reaching, "peers_missing", lambda: "sb3_contrib not installed")
    with pytest.warns(RuntimeWarning, match="skipping the sb3_contrib peer rows"):
        result = run_stage("reaching", "tiny", tmp_path / "run", progress=False, trials=1,
                           algorithms="trpo", variants=["faithful", "sb3_contrib"],
                           reward_types="continuous")
    assert set(result.tables["table1"].variant) == {"faithful"}
    assert result.provenance["skipped"] == {"sb3_contrib": "sb3_contrib not installed"}
    with pytest.raises(ValueError, match="nothing to run.*sb3_contrib not installed"):
        run_stage("reaching", "tiny", tmp_path / "none", progress=False,
                  variants="sb3_contrib")
    assert not (tmp_path / "none").exists()


@pytest.mark.skipif(reaching.peers_missing() is not None, reason="peers extra not installed")
def test_sb3_peer_has_the_same_budget_and_targets():
    config = TrialConfig("trpo", "sb3_contrib", "discrete", 0, n_iterations=2, n_episodes=4,
                         n_targets=4, behavior=TINY_GRASP)
    result = run_trial(config)
    assert result.curves.episodes.tolist() == [4, 8]
    # trained on the discrete reward: each iteration's mean is a mean of 4 levels in ±{0.5, 1}
    assert np.isin(result.curves.mean_reward * 4, np.arange(-4, 4.5, 0.5)).all()
    np.testing.assert_allclose(result.curves.mean_reward, result.curves.mean_discrete)
    assert len(result.evaluation) == 4


def test_cli_runs_the_protocol(tmp_path, capsys):
    out = tmp_path / "reaching"
    assert main(["reaching", "--profile", "tiny", "--trials", "1", "--algorithms", "trpo",
                 "--variants", "faithful", "--reward-types", "continuous", "--max-kl", "0.02",
                 "--out", str(out), "--no-progress"]) == 0
    table = pd.read_csv(out / "table1.csv")
    assert set(table.algorithm) == {"trpo"} and set(table.reward_type) == {"continuous"}
    assert (out / "fig6_reaching_curves.png").exists()
    assert not (out / "fig6_reaching_curves_all_variants.png").exists()
    config = json.loads((out / "config.json").read_text())
    assert config["protocol"]["max_kl"] == 0.02 and config["changed"]["max_kl"] == 0.02
    printed = capsys.readouterr().out
    assert "| TRPO | " in printed and f"wrote {out}" in printed
