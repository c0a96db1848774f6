"""train_policy = Algorithm 1 (paper Sec. III-C): records, reproducibility, evaluation."""

import numpy as np
import pandas as pd
import pytest

from dppt.algos import CORRECTED, evaluate_policy, make_algorithm, train_policy
from dppt.policy import GaussianMLPPolicy, LinearBandit, LinearFeatureBaseline
from dppt.policy.baseline import NoBaseline


class CountingBandit(LinearBandit):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.batches = []

    def reset(self, n, rng):
        self.batches.append(n)
        return super().reset(n, rng)


@pytest.mark.parametrize("name", ["trpo", "vpg", "reps", "cem", "trpo_replay", "more"])
def test_record_has_one_row_per_iteration_with_diagnostics(name):
    bandit = CountingBandit(2, seed=0)
    record, policy = train_policy(bandit, name, n_iterations=3, n_episodes=10, seed=0)
    assert bandit.batches == [10, 10, 10]
    assert list(record.iteration) == [0, 1, 2]
    common = {"iteration", "mean_reward", "std_reward", "kl", "policy_std", "restored"}
    specific = {
        "trpo": {"surrogate_before", "surrogate_after", "backtracks", "accepted"},
        "vpg": {"loss_before", "loss_after", "grad_norm"},
        "reps": {"eta", "dual_before", "dual_after", "weight_entropy", "weights_kl"},
        "cem": {"n_elites", "elite_std", "sample_std"},
        "trpo_replay": {"surrogate_before", "accepted", "buffer", "effective_attempts"},
        "more": {"eta", "model_r2", "buffer", "step_kl"},
    }[name]
    assert common | specific <= set(record.columns)
    assert record[["mean_reward", "std_reward", "kl", "policy_std"]].notna().all().all()
    assert isinstance(policy, GaussianMLPPolicy)


@pytest.mark.parametrize("name, kwargs", [("trpo", {}), ("cem", {}), ("reps", CORRECTED["reps"]),
                                          ("trpo_replay", {}), ("more", {})])
def test_same_seed_gives_identical_records(name, kwargs):
    def run(seed):
        algo = make_algorithm(name, GaussianMLPPolicy(2, seed=seed), **kwargs)
        return train_policy(LinearBandit(2, seed=1), algo, n_iterations=4, seed=seed)

    (a, pa), (b, pb), (c, _) = run(3), run(3), run(4)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert np.array_equal(pa.get_flat(), pb.get_flat())
    assert not a.mean_reward.equals(c.mean_reward)


def test_algorithm_by_name_is_seeded_too():
    runs = [train_policy(LinearBandit(16, seed=1), "trpo", n_iterations=3, seed=5)[0] for _ in "ab"]
    pd.testing.assert_frame_equal(*runs, check_exact=True)


def test_evaluate_policy_uses_the_mean_action():
    bandit = LinearBandit(2, seed=0)
    policy = GaussianMLPPolicy(2, seed=0)
    rewards = evaluate_policy(bandit, policy, n_episodes=50, seed=1)
    states = bandit.reset(50, np.random.default_rng(1))
    assert np.array_equal(rewards, bandit.reward(states, np.zeros((50, 5))))
    stochastic = evaluate_policy(bandit, policy, n_episodes=50, seed=1, deterministic=False)
    assert not np.array_equal(rewards, stochastic)


def test_bad_arguments_raise_value_errors():
    with pytest.raises(ValueError, match="n_iterations must be a positive integer"):
        train_policy(LinearBandit(2), "trpo", n_iterations=0)
    with pytest.raises(ValueError, match="n_episodes must be a positive integer"):
        train_policy(LinearBandit(2), "trpo", n_episodes=2.5)
    names = r"\['cem', 'more', 'reps', 'trpo', 'trpo_replay', 'vpg'\]"
    with pytest.raises(ValueError, match=rf"name must be one of {names}"):
        train_policy(LinearBandit(2), "ppo")


@pytest.mark.parametrize("name", ["trpo", "vpg"])
def test_baseline_none_changes_the_run_and_unknown_baselines_are_rejected(name):
    def run(baseline):
        algo = make_algorithm(name, GaussianMLPPolicy(2, seed=3), baseline=baseline)
        record, policy = train_policy(LinearBandit(2, seed=1), algo, n_iterations=5, seed=3)
        return algo, record, policy

    (linear, a, pa), (none, b, pb) = run("linear"), run("none")
    assert isinstance(linear.baseline, LinearFeatureBaseline)
    assert isinstance(none.baseline, NoBaseline)
    assert none.baseline.predict(np.ones((4, 2))).tolist() == [0.0] * 4
    # the linear baseline predicts 0 until its first fit, so the first update is the same and
    # so are the episodes of iteration 1 (same seed)...
    pd.testing.assert_frame_equal(a.iloc[:1], b.iloc[:1], check_exact=True)
    assert a.mean_reward.iloc[1] == b.mean_reward.iloc[1]
    # ...from the second update on the advantages differ, hence the steps and the episodes
    assert a.kl.iloc[1] != b.kl.iloc[1]
    assert not np.allclose(a.mean_reward.iloc[2:], b.mean_reward.iloc[2:])
    assert not np.array_equal(pa.get_flat(), pb.get_flat())
    with pytest.raises(ValueError, match=r"baseline must be one of \('linear', 'none'\)"):
        make_algorithm(name, GaussianMLPPolicy(2), baseline="mean")
