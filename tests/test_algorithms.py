"""The common algorithm interface (docs/design.md §7, §10): registry, input validation, the
restore of non-finite updates, and the plus algorithms on the bandit."""

import copy

import numpy as np
import pytest
import torch

from dppt.algos import (
    ALGORITHMS,
    CORRECTED,
    TRPO,
    Algorithm,
    ContextualMORE,
    ReplayTRPO,
    make_algorithm,
    train_policy,
)
from dppt.algos.base import centered_advantages
from dppt.policy import GaussianMLPPolicy, LinearBandit

VARIANTS = [
    ("trpo", {}),
    ("vpg", {}),
    ("reps", {}),
    ("reps", CORRECTED["reps"]),
    ("cem", {}),
    ("cem", CORRECTED["cem"]),
    ("trpo_replay", {}),
    ("trpo_replay", {"std_rule": "trust_region"}),
    ("more", {}),
    ("more", {"centred": False}),
]


def batch(algo, n=25, seed=0):
    bandit, rng = LinearBandit(algo.policy.state_dim, seed=seed), np.random.default_rng(seed)
    states = bandit.reset(n, rng)
    actions = algo.act(states, rng)
    return states, actions, bandit.step(actions)


def test_registry_knows_the_paper_algorithms_and_the_plus_ones():
    assert set(ALGORITHMS) == {"trpo", "vpg", "reps", "cem", "trpo_replay", "more"}
    for name in ALGORITHMS:
        assert make_algorithm(name.upper(), GaussianMLPPolicy(2)).name == name
    with pytest.raises(ValueError, match=r"name must be one of .*got 'ppo'"):
        make_algorithm("ppo", GaussianMLPPolicy(2))
    with pytest.raises(ValueError, match="policy must be a GaussianMLPPolicy"):
        make_algorithm("trpo", torch.nn.Linear(2, 5))


@pytest.mark.parametrize("name, kwargs", VARIANTS)
def test_bad_batches_raise_clear_value_errors(name, kwargs):
    algo = make_algorithm(name, GaussianMLPPolicy(2, seed=0), **kwargs)
    states, actions, rewards = batch(algo)
    theta = algo.policy.get_flat()
    with pytest.raises(ValueError, match=r"rewards must have shape \[25\] to match states"):
        algo.update(states, actions, rewards[:-1])
    with pytest.raises(ValueError, match=r"actions must have shape \[25, 5\] to match states"):
        algo.update(states, actions[:-1], rewards)
    with pytest.raises(ValueError, match=r"states must have shape \[n, 2\]"):
        algo.update(np.zeros((25, 3)), actions, rewards)
    nan_rewards = rewards.copy()
    nan_rewards[[3, 7]] = np.nan
    with pytest.raises(
        ValueError, match=r"rewards must be finite, got NaN/inf in episode\(s\) \[3, 7\]"
    ):
        algo.update(states, actions, nan_rewards)
    assert np.array_equal(algo.policy.get_flat(), theta)  # nothing changed
    algo.update(states, actions, rewards)  # the valid batch still works afterwards


@pytest.mark.parametrize("name, kwargs", VARIANTS)
def test_non_finite_update_restores_parameters_and_state(name, kwargs, monkeypatch):
    algo = make_algorithm(name, GaussianMLPPolicy(2, seed=0), **kwargs)
    algo.update(*batch(algo, seed=1))  # some state (baseline, Adam moments, η, elite std)
    states, actions, rewards = batch(algo, seed=2)
    theta = algo.policy.get_flat()
    state = copy.deepcopy({k: v for k, v in vars(algo).items() if k != "policy"})
    real = type(algo)._update

    def poisoned(self, *args):
        info = real(self, *args)
        with torch.no_grad():
            next(self.policy.parameters())[0] = float("nan")
        return info

    monkeypatch.setattr(type(algo), "_update", poisoned)
    with pytest.warns(RuntimeWarning, match="non-finite parameters; restored"):
        info = algo.update(states, actions, rewards)
    assert info["restored"] and info["kl"] == 0.0
    assert np.array_equal(algo.policy.get_flat(), theta)
    for key in ("eta", "v", "std", "iteration"):
        if key in state:
            assert np.array_equal(getattr(algo, key), state[key])
    if "buffer" in state:  # the failed batch is not kept among the past attempts
        assert len(algo.buffer) == len(state["buffer"]) == 1
    if name == "vpg":
        for p in algo.optimizer.state.values():
            assert p["step"] == 1


def test_vpg_with_infinite_learning_rate_is_restored():
    algo = make_algorithm("vpg", GaussianMLPPolicy(2, seed=0), learning_rate=float("inf"))
    states, actions, rewards = batch(algo)
    theta = algo.policy.get_flat()
    with pytest.warns(RuntimeWarning):
        assert algo.update(states, actions, rewards)["restored"]
    assert np.array_equal(algo.policy.get_flat(), theta)


def test_centered_advantages_are_a_z_score():
    adv = centered_advantages(np.array([1.0, 2.0, 6.0]), np.array([0.0, 1.0, 1.0]))
    assert np.allclose(adv, (np.array([1, 1, 5]) - 7 / 3) / (np.std([1, 1, 5]) + 1e-8))
    assert np.array_equal(centered_advantages(np.ones(4), np.zeros(4)), np.zeros(4))


def test_base_class_is_abstract():
    with pytest.raises(NotImplementedError):
        Algorithm(GaussianMLPPolicy(2)).update(np.zeros((2, 2)), np.zeros((2, 5)), np.zeros(2))


@pytest.mark.parametrize("cls", [ReplayTRPO, ContextualMORE])
@pytest.mark.parametrize("state_dim", [2, 16])
def test_plus_algorithms_improve_the_bandit_in_every_seed_and_beat_faithful_trpo(cls, state_dim):
    eval_states = np.random.default_rng(999).standard_normal((500, state_dim))
    for seed in range(8):
        bandit = LinearBandit(state_dim, seed=100 + seed)
        initial = bandit.expected_reward(GaussianMLPPolicy(state_dim, seed=seed), eval_states)
        final = {}
        for algorithm in (TRPO, cls):
            _, policy = train_policy(bandit, algorithm(GaussianMLPPolicy(state_dim, seed=seed)),
                                     seed=seed)
            final[algorithm] = bandit.expected_reward(policy, eval_states)
        assert final[cls] > initial + 1.0, seed
        assert final[cls] > final[TRPO], seed


def test_every_registered_algorithm_is_a_module_the_trial_fingerprint_knows():
    from dppt.reproduce.stages import ALGORITHM_MODULES

    assert sorted(cls.__module__ for cls in ALGORITHMS.values()) == sorted(ALGORITHM_MODULES)
