"""CEM (docs/design.md §7): parameter-space sampling, the faithful single elite, the corrected
variant."""

import numpy as np
import pytest

from dppt.algos import CEM, CORRECTED, train_policy
from dppt.policy import GaussianMLPPolicy, LinearBandit

SEEDS = range(5)


def run_iterations(cem, bandit, rng, n=3):
    for k in range(n):
        states = bandit.reset(25, rng)
        actions = cem.act(states, rng)
        samples = cem.samples.copy()
        rewards = bandit.step(actions)
        yield k, samples, rewards, cem.update(states, actions, rewards)


def test_act_draws_one_parameter_vector_per_episode():
    policy = GaussianMLPPolicy(2, seed=0)
    mean = policy.get_flat()
    cem, rng = CEM(policy), np.random.default_rng(0)
    states = rng.normal(size=(25, 2))
    actions = cem.act(states, rng)
    assert cem.samples.shape == (25, policy.n_params) and actions.shape == (25, 5)
    assert np.array_equal(policy.get_flat(), mean)  # act leaves the policy at the mean
    z = (cem.samples - mean) / np.sqrt(2.0)  # iteration 0: sqrt(init_std² + extra_std²)
    assert abs(z.std() - 1) < 0.01 and abs(z.mean()) < 0.01
    # each action comes from its own sample's policy
    rng = np.random.default_rng(1)
    actions = cem.act(states[:2], rng)
    replay = np.random.default_rng(1)
    replay.standard_normal(cem.samples.shape)
    for theta, s, a in zip(cem.samples, states[:2], actions, strict=True):
        policy.set_flat(theta)
        assert np.array_equal(policy.sample(s, replay), a)


def test_faithful_cem_keeps_a_single_elite_and_its_std_collapses():
    bandit, policy = LinearBandit(2, seed=0), GaussianMLPPolicy(2, seed=0)
    cem = CEM(policy)
    for k, samples, rewards, info in run_iterations(cem, bandit, np.random.default_rng(0)):
        assert info["n_elites"] == 1
        assert np.array_equal(policy.get_flat(), samples[np.argmax(rewards)])  # rllab's best_x
        assert info["elite_std"] == 0.0 and np.all(cem.std == 0.0)
        assert info["sample_std"] == pytest.approx(np.sqrt(1 - (k + 1) / 100))  # extra std only
        assert info["elite_reward"] == rewards.max()


def test_corrected_cem_keeps_min_elites_and_searches_only_log_std_and_output_layer():
    bandit, policy = LinearBandit(2, seed=0), GaussianMLPPolicy(2, seed=0)
    theta0 = policy.get_flat()
    cem = CEM(policy, **CORRECTED["cem"])
    searched = cem.scale > 0
    n_out = 32 * 5 + 5
    assert searched[:5].all() and searched[-n_out:].all() and searched.sum() == 5 + n_out
    assert np.allclose(cem.scale[-n_out:], 1 / np.sqrt(32))
    for _, samples, rewards, info in run_iterations(cem, bandit, np.random.default_rng(0)):
        best = np.argsort(-rewards)[:10]
        assert info["n_elites"] == 10
        assert np.allclose(policy.get_flat()[searched], samples[best].mean(axis=0)[searched])
        assert np.array_equal(policy.get_flat()[~searched], theta0[~searched])  # hidden fixed
        assert np.allclose(cem.std, samples[best].std(axis=0))
        assert np.all(cem.std[~searched] == 0) and cem.std[:5].min() > 0.1  # a real spread


@pytest.mark.parametrize("state_dim", [2, 16])
def test_corrected_cem_improves_the_bandit_in_every_seed_and_faithful_does_not(state_dim):
    """25 episodes x 15 iterations (the train_policy defaults); see cem.py for the numbers."""
    eval_states = np.random.default_rng(99).normal(size=(2000, state_dim))
    for seed in SEEDS:
        bandit = LinearBandit(state_dim, seed=100 + seed)
        initial = bandit.expected_reward(GaussianMLPPolicy(state_dim, seed=seed), eval_states)
        final = {}
        for variant, kwargs in (("faithful", {}), ("corrected", CORRECTED["cem"])):
            cem = CEM(GaussianMLPPolicy(state_dim, seed=seed), **kwargs)
            record, policy = train_policy(bandit, cem, seed=seed)
            assert len(record) == 15
            final[variant] = bandit.expected_reward(policy, eval_states)
            assert (record.n_elites == (1 if variant == "faithful" else 10)).all()
        assert final["faithful"] < initial - 100  # rllab's unit noise on every parameter
        assert final["corrected"] > initial + 1.0


def test_update_needs_the_batch_from_act():
    cem = CEM(GaussianMLPPolicy(2))
    with pytest.raises(ValueError, match="call act"):
        cem.update(np.zeros((25, 2)), np.zeros((25, 5)), np.zeros(25))
    with pytest.raises(ValueError, match="min_elites"):
        CEM(GaussianMLPPolicy(2), min_elites=0)
    with pytest.raises(ValueError, match=r"search must be one of \('all', 'output'\)"):
        CEM(GaussianMLPPolicy(2), search="hidden")
