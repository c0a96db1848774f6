"""Behaviour super-layer: blind controllers, datasets, the trajectory VAE (issue 3)."""

import dataclasses

import numpy as np
import pytest
import torch

from dppt.behavior.blind import GraspBlindConfig, grasp_trajectories, throw_trajectories
from dppt.behavior.dataset import build_dataset
from dppt.behavior.evaluate import within_limits
from dppt.behavior.vae import TrajectoryVAE, VAEConfig, decode, reconstruct, train_vae
from dppt.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from dppt.sim import arm
from dppt.sim.tasks.throw import THROW_HOME

TINY_VAE = VAEConfig(epochs=12, batch_size=50)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    return tmp_path


def test_blind_grasp_trajectories_respect_limits_and_reach_the_table(tasks, rng):
    u = grasp_trajectories(150, rng)
    assert u.shape == (150, arm.T, arm.N_JOINTS)
    assert np.all(np.abs(u) <= arm.VMAX)
    assert np.all(within_limits(u, arm.HOME_QPOS))
    task = tasks("reach", "sim")
    out = task.execute(u, task.make_scene(0))
    assert out.velocity_clipped == 0 and out.position_clipped == 0
    assert out.joint_limit_violations == 0
    x0, x1, y0, y1 = GraspBlindConfig().region
    inside = ((out.tool_final[:, 0] > x0 - 0.05) & (out.tool_final[:, 0] < x1 + 0.05)
              & (out.tool_final[:, 1] > y0 - 0.05) & (out.tool_final[:, 1] < y1 + 0.05))
    assert inside.mean() > 0.95


def test_blind_throws_respect_limits_and_spread(tasks, rng):
    u = throw_trajectories(150, rng)
    assert np.all(np.abs(u) <= arm.VMAX) and np.all(within_limits(u, THROW_HOME))
    task = tasks("throw", "sim")
    out = task.execute(u, task.make_scene(0))
    assert out.velocity_clipped == 0 and out.position_clipped == 0
    land = out.extra["landing"]
    assert np.ptp(land[:, 0]) > 0.5 and np.ptp(land[:, 1]) > 0.5  # a wide spread of landings


def test_dataset_cache_reused_and_rebuilt(cache):
    a = build_dataset("grasp", 30, seed=1, progress=False)
    files = sorted((cache / "behavior").iterdir())
    assert len(files) == 1 and a.seconds > 0
    stamp = files[0].stat().st_mtime_ns
    b = build_dataset("grasp", 30, seed=1, progress=False)  # same config: loaded
    assert files[0].stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    other = dataclasses.replace(GraspBlindConfig(), lift=(0.10, 0.12))
    c = build_dataset("grasp", 30, seed=1, config=other, progress=False)  # another: rebuilt
    assert c.key != a.key and len(list((cache / "behavior").iterdir())) == 2
    assert not np.array_equal(a.trajectories, c.trajectories)


def test_same_seed_same_dataset_and_weights(cache):
    a = build_dataset("throw", 40, seed=3, progress=False, use_cache=False)
    b = build_dataset("throw", 40, seed=3, progress=False, use_cache=False)
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    np.testing.assert_array_equal(a.outcomes, b.outcomes)
    config = dataclasses.replace(TINY_VAE, epochs=2)
    m1, _ = train_vae(a.trajectories, config, progress=False)
    m2, _ = train_vae(a.trajectories, config, progress=False)
    for p1, p2 in zip(m1.state_dict().values(), m2.state_dict().values(), strict=True):
        assert torch.equal(p1, p2)
    c = build_dataset("throw", 40, seed=4, progress=False, use_cache=False)
    assert not np.array_equal(a.trajectories, c.trajectories)


@pytest.fixture(scope="module")
def small_vae():
    u = grasp_trajectories(400, np.random.default_rng(0))
    model, history = train_vae(u[:300], TINY_VAE, progress=False)
    return model, history, u


def test_briefly_trained_vae_beats_the_mean(small_vae):
    model, history, u = small_vae
    held = u[300:]
    rmse = np.sqrt(((reconstruct(model, held) - held) ** 2).mean())
    baseline = np.sqrt(((u[:300].mean(axis=0) - held) ** 2).mean())
    assert rmse < 0.7 * baseline
    assert history["loss"][-1] < history["loss"][0]
    prior = decode(model, np.random.default_rng(1).standard_normal((200, 5)))
    assert prior.shape == (200, arm.T, arm.N_JOINTS) and np.all(np.isfinite(prior))


def test_checkpoint_round_trip_and_validation(small_vae, tmp_path):
    model, _, u = small_vae
    stem = tmp_path / "vae"
    save_checkpoint(stem, model, kind="trajectory_vae", config=model.config, data_hash="abc")
    loaded = TrajectoryVAE(model.config)
    load_checkpoint(stem, loaded, kind="trajectory_vae", config=model.config, data_hash="abc")
    np.testing.assert_array_equal(reconstruct(loaded, u[:5]), reconstruct(model, u[:5]))
    with pytest.raises(CheckpointError, match="config differs in"):
        load_checkpoint(stem, TrajectoryVAE(model.config), kind="trajectory_vae",
                        config=dataclasses.replace(model.config, kl_weight=0.5))
    with pytest.raises(CheckpointError, match="trained on data"):
        load_checkpoint(stem, TrajectoryVAE(model.config), kind="trajectory_vae",
                        data_hash="other")
    wide = dataclasses.replace(model.config, latent_dim=6)
    with pytest.raises(CheckpointError, match="parameter shapes differ"):
        load_checkpoint(stem, TrajectoryVAE(wide), kind="trajectory_vae")
    with pytest.raises(CheckpointError, match="kind='trajectory_vae', expected 'policy'"):
        load_checkpoint(stem, TrajectoryVAE(model.config), kind="policy")


def test_bad_inputs():
    with pytest.raises(ValueError, match="behavior must be one of"):
        build_dataset("juggle", 10)
    with pytest.raises(ValueError, match="n must be a positive"):
        build_dataset("grasp", 0)
    with pytest.raises(ValueError, match=r"trajectories must have shape \[N >= 2, 20, 7\]"):
        train_vae(np.zeros((10, 20, 6)))
