"""TRPO (docs/design.md §7): exact KL Hessian-vector product, trust region, rejected steps,
learning."""

import copy

import numpy as np
import pytest
import torch
from torch.distributions import kl_divergence

from dppt.algos import TRPO, VPG, train_policy
from dppt.algos.trpo import conjugate_gradient
from dppt.policy import GaussianMLPPolicy, LinearBandit

SEEDS = range(5)


def random_policy(state_dim: int, seed: int = 0) -> GaussianMLPPolicy:
    """A policy away from the zero-output initialisation, so every layer has a gradient."""
    policy = GaussianMLPPolicy(state_dim, seed=seed)
    policy.set_flat(np.random.default_rng(seed).normal(scale=0.3, size=policy.n_params))
    return policy


def kl_of(old: GaussianMLPPolicy, new: GaussianMLPPolicy, s: torch.Tensor) -> torch.Tensor:
    """Mean KL(old‖new) with torch.distributions (independent of the algorithm's formula)."""
    with torch.no_grad():
        p = old.distribution(s)
    return kl_divergence(p, new.distribution(s)).sum(-1).mean()


def test_hvp_matches_dense_fisher_and_finite_differences():
    policy = random_policy(2)
    trpo = TRPO(policy)
    s = policy.as_tensor(np.random.default_rng(1).normal(size=(25, 2)))
    hvp = trpo.kl_hvp(s)
    params = list(policy.parameters())

    # Dense Fisher = Hessian of the KL at θ_old: mean_s J_μᵀ diag(1/σ²) J_μ, and 2·I for log σ.
    mean, log_std = policy(s)
    jac = torch.stack(
        [
            torch.nn.utils.parameters_to_vector(
                torch.autograd.grad(m, params, retain_graph=True, materialize_grads=True)
            )
            for m in mean.reshape(-1)
        ]
    )  # [n·5, P]
    inv_var = torch.exp(-2 * log_std).reshape(-1)
    fisher = jac.T @ (inv_var[:, None] * jac) / len(s)
    fisher[:5, :5] += 2 * torch.eye(5, dtype=fisher.dtype)  # log_std is first in the flat vector

    theta0 = policy.get_flat()
    old = copy.deepcopy(policy)
    rng = np.random.default_rng(2)
    for _ in range(3):
        v = torch.as_tensor(rng.normal(size=policy.n_params))
        v /= v.norm()
        hv = hvp(v) - trpo.damping * v
        dense = fisher @ v
        assert (hv - dense).norm() / dense.norm() < 1e-4

        h, grads = 1e-5, []
        for sign in (1, -1):
            policy.set_flat(theta0 + sign * h * v.numpy())
            kl = kl_of(old, policy, s)
            grads.append(torch.nn.utils.parameters_to_vector(torch.autograd.grad(kl, params)))
        policy.set_flat(theta0)
        fd = (grads[0] - grads[1]) / (2 * h)
        assert (hv - fd).norm() / fd.norm() < 1e-4


def test_conjugate_gradient_solves_spd_system():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    a = torch.as_tensor(a @ a.T + 6 * np.eye(6))
    b = torch.as_tensor(rng.normal(size=6))
    x = conjugate_gradient(lambda v: a @ v, b, iters=10)
    assert torch.allclose(a @ x, b, atol=1e-8)
    assert torch.equal(
        conjugate_gradient(lambda v: a @ v, torch.zeros(6, dtype=a.dtype)),
        torch.zeros(6, dtype=a.dtype),
    )


@pytest.mark.parametrize("state_dim", [2, 16])
def test_accepted_steps_keep_kl_within_delta_and_improve_the_surrogate(state_dim):
    n_updates = n_accepted = 0
    for seed in SEEDS:
        bandit = LinearBandit(state_dim, seed=100 + seed)
        policy = GaussianMLPPolicy(state_dim, seed=seed)
        trpo, rng = TRPO(policy), np.random.default_rng(seed)
        for _ in range(4):
            states = bandit.reset(25, rng)
            actions = trpo.act(states, rng)
            rewards = bandit.step(actions)
            adv = rewards - trpo.baseline.predict(states)
            adv = torch.as_tensor((adv - adv.mean()) / (adv.std() + 1e-8))
            old = copy.deepcopy(policy)
            info = trpo.update(states, actions, rewards)
            s, a = policy.as_tensor(states), policy.as_tensor(actions)
            with torch.no_grad():
                kl = kl_of(old, policy, s).item()
                ratio = torch.exp(policy.log_prob(s, a) - old.log_prob(s, a))
                surrogate = (ratio * adv).mean().item()
            n_updates += 1
            if info["accepted"]:
                n_accepted += 1
                assert kl <= 0.01 * 1.01
                assert surrogate > adv.mean().item()
                assert surrogate == pytest.approx(info["surrogate_after"], rel=1e-9, abs=1e-12)
                assert info["kl"] == pytest.approx(kl, rel=1e-6)
            else:
                assert np.array_equal(policy.get_flat(), old.get_flat())
    assert n_accepted >= 0.9 * n_updates


def _bandit_batch(state_dim=2, seed=0):
    bandit, policy = LinearBandit(state_dim, seed=seed), GaussianMLPPolicy(state_dim, seed=seed)
    policy.set_flat(np.random.default_rng(seed).normal(scale=0.3, size=policy.n_params))
    rng = np.random.default_rng(seed)
    states = bandit.reset(25, rng)
    actions = policy.sample(states, rng)
    return policy, states, actions, bandit.step(actions)


def test_zero_advantage_step_is_rejected_bit_identically():
    policy, states, actions, _ = _bandit_batch()
    before = [p.detach().clone() for p in policy.parameters()]
    info = TRPO(policy).update(states, actions, np.full(25, 0.7))  # constant reward: A = 0
    assert not info["accepted"] and info["backtracks"] == 15 and info["kl"] == 0.0
    assert all(torch.equal(b, p) for b, p in zip(before, policy.parameters(), strict=True))


def test_failed_line_search_restores_parameters_bit_identically(monkeypatch):
    policy, states, actions, rewards = _bandit_batch()
    trpo = TRPO(policy)
    tried = []
    real = TRPO.surrogate_and_kl

    def always_violates(self, *args):
        tried.append(self.policy.get_flat())
        surrogate, kl = real(self, *args)
        return surrogate, kl + float("inf")

    monkeypatch.setattr(TRPO, "surrogate_and_kl", always_violates)
    before = [p.detach().clone() for p in policy.parameters()]
    info = trpo.update(states, actions, rewards)
    assert not info["accepted"] and info["backtracks"] == 15
    assert len(tried) == 1 + 15 and not np.array_equal(tried[-1], tried[0])  # it did move
    assert all(torch.equal(b, p) for b, p in zip(before, policy.parameters(), strict=True))


@pytest.mark.parametrize("state_dim", [2, 16])
def test_trpo_improves_the_bandit_in_every_seed_and_beats_vpg(state_dim):
    eval_states = np.random.default_rng(99).normal(size=(2000, state_dim))
    gains = []
    for seed in SEEDS:
        bandit = LinearBandit(state_dim, seed=100 + seed)
        initial = bandit.expected_reward(GaussianMLPPolicy(state_dim, seed=seed), eval_states)
        finals = {}
        for algo_class in (TRPO, VPG):
            algo = algo_class(GaussianMLPPolicy(state_dim, seed=seed))
            record, policy = train_policy(bandit, algo, seed=seed)
            finals[algo_class] = bandit.expected_reward(policy, eval_states)
            if algo_class is TRPO:
                accepted = record[record.accepted]
                assert (accepted.kl <= 0.01 * 1.01).all()
                assert (accepted.surrogate_after > accepted.surrogate_before).all()
                gains.append(record.mean_reward.iloc[-3:].mean() - record.mean_reward.iloc[0])
        assert finals[TRPO] > initial + 0.5  # exact expected reward, every seed
        assert finals[TRPO] > finals[VPG]
    assert np.mean(gains) > 0  # the noisy per-iteration record improves on average too


def test_trpo_update_benchmark_runs_and_restores_threads():
    from dppt.algos.benchmarks import policy_forward_backward_ms, trpo_update_ms

    threads = torch.get_num_threads()
    ms, bare = trpo_update_ms(repeats=3), policy_forward_backward_ms(repeats=3)
    # no timing bar here (docs/design.md §10): `dppt bench` reports it
    assert 0 < bare < ms < float("inf")
    assert torch.get_num_threads() == threads
