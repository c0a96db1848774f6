"""Behaviour super-layer (paper Sec. III-B; docs/design.md §5): blind controllers, datasets, the
trajectory VAE, the cached behaviour models and ``dppt train-behavior``."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from dppt.behavior.blind import (
    THROW_DEMONSTRATIONS,
    THROW_TARGETS,
    GraspBlindConfig,
    ThrowBlindConfig,
    demonstrate_throw,
    grasp_trajectories,
    throw_landings,
    throw_trajectories,
)
from dppt.behavior.dataset import build_dataset
from dppt.behavior.evaluate import evaluate_behavior, in_region, within_limits
from dppt.behavior.model import behavior_model, checkpoint_stem, load_behavior, model_key
from dppt.behavior.vae import TrajectoryVAE, VAEConfig, decode, reconstruct, train_vae
from dppt.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from dppt.protocols import make_protocol
from dppt.sim import arm
from dppt.sim.tasks import Throw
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


def test_stored_throw_demonstrations_land_on_their_targets(tasks):
    targets = np.array(THROW_TARGETS)
    assert len(THROW_DEMONSTRATIONS) == len(targets) and in_region(targets, Throw.region).all()
    land = throw_landings(np.array(THROW_DEMONSTRATIONS), tasks("throw", "sim"))
    assert np.linalg.norm(land - targets, axis=1).max() < 0.02
    # the scripted demonstrator regenerates what is stored
    np.testing.assert_allclose(demonstrate_throw(THROW_TARGETS[0], tasks("throw", "sim")),
                               THROW_DEMONSTRATIONS[0], atol=2e-3)


def test_blind_throws_respect_limits_and_fill_the_region(tasks, rng):
    u = throw_trajectories(300, rng)
    assert np.all(np.abs(u) <= arm.VMAX) and np.all(within_limits(u, THROW_HOME))
    task = tasks("throw", "sim")
    out = task.execute(u, task.make_scene(0))
    assert out.velocity_clipped == 0 and out.position_clipped == 0
    land = out.extra["landing"][:, :2]
    x0, x1, y0, y1 = Throw.region
    assert in_region(land, Throw.region).mean() >= 0.85
    assert np.linalg.norm(land.mean(0) - [(x0 + x1) / 2, (y0 + y1) / 2]) < 0.05
    assert np.ptp(land[:, 0]) > 0.5 * (x1 - x0) and np.ptp(land[:, 1]) > 0.5 * (y1 - y0)


def test_dataset_cache_reused_and_rebuilt(cache):
    a = build_dataset("grasp", 30, seed=1, progress=False)
    files = sorted((cache / "behavior").glob("*.npz"))
    assert len(files) == 1 and a.seconds > 0
    assert (cache / "behavior" / f"{files[0].name}.sha256").exists()  # with its digest
    stamp = files[0].stat().st_mtime_ns
    b = build_dataset("grasp", 30, seed=1, progress=False)  # same config: loaded
    assert files[0].stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    other = dataclasses.replace(GraspBlindConfig(), lift=(0.10, 0.12))
    c = build_dataset("grasp", 30, seed=1, config=other, progress=False)  # another: rebuilt
    assert c.key != a.key and len(list((cache / "behavior").glob("*.npz"))) == 2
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


def test_behavior_model_spec_key_and_cached_load(cache):
    protocol = make_protocol("behavior", "tiny", n_trajectories=60, epochs=2)
    spec = behavior_model("grasp", protocol)
    assert (spec.behavior, spec.n_trajectories, spec.seed) == ("grasp", 60, 0)
    assert (spec.vae.epochs, spec.vae.latent_dim, spec.vae.kl_weight) == (2, 5, 0.05)
    tiny = make_protocol("behavior", "tiny")
    assert behavior_model("throw", "tiny") == behavior_model("throw", tiny)
    assert behavior_model("throw", "tiny").n_trajectories == tiny.n_trajectories
    # the cache key is known before training and changes with the data and the VAE config
    key = model_key(spec)
    assert key == model_key(behavior_model("grasp", protocol))
    assert model_key(dataclasses.replace(spec, n_trajectories=61)) != key
    assert model_key(dataclasses.replace(spec, vae=dataclasses.replace(spec.vae,
                                                                       kl_weight=0.1))) != key
    stem = checkpoint_stem(spec)
    assert stem.name == f"vae-grasp-{key}" and not stem.with_suffix(".pt").exists()
    model, info = load_behavior(spec, progress=False)
    assert info["trained"] and info["key"] == stem.name and stem.with_suffix(".pt").exists()
    again, info = load_behavior(spec, progress=False)  # loaded, the same weights, frozen
    assert not info["trained"] and info["key"] == stem.name and not again.training
    assert not any(p.requires_grad for p in again.parameters())
    for p1, p2 in zip(model.state_dict().values(), again.state_dict().values(), strict=True):
        assert torch.equal(p1, p2)
    # a corrupt checkpoint is reported with its path and retrained
    stem.with_suffix(".pt").write_bytes(b"not a checkpoint")
    with pytest.warns(RuntimeWarning, match=f"corrupt or truncated cache file .*{stem.name}"):
        _, info = load_behavior(spec, progress=False)
    assert info["trained"]
    with pytest.raises(ValueError, match="behavior must be one of"):
        behavior_model("juggle", "tiny")
    with pytest.raises(ValueError, match="epochs must be .*, got 0"):
        make_protocol("behavior", "tiny", epochs=0)
    with pytest.raises(ValueError, match=r"behaviors must be among \('grasp', 'throw'\)"):
        make_protocol("behavior", "tiny", behaviors=["juggle"])


def test_train_behavior_command_writes_the_report(cache, tmp_path, capsys):
    from dppt.cli import main

    out = tmp_path / "behavior"
    assert main(["train-behavior", "--profile", "tiny", "--behaviors", "grasp",
                 "--n-trajectories", "60", "--epochs", "2", "--out", str(out),
                 "--no-progress"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert {"grasp.json", "grasp_reconstructions.png", "grasp_traversal.png", "summary.csv",
            "config.json", "provenance.json"} <= {p.name for p in out.iterdir()}
    spec = behavior_model("grasp", make_protocol("behavior", "tiny", n_trajectories=60,
                                                 epochs=2))
    report = json.loads((out / "grasp.json").read_text())
    assert report["checkpoint"] == checkpoint_stem(spec).name
    assert (report["behavior"], report["n_trajectories"], report["epochs"]) == ("grasp", 60, 2)
    assert 0 <= report["prior_valid_fraction"] <= 1 and report["coverage_cm_median"] > 0
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["checkpoints"] == {"grasp": checkpoint_stem(spec).name}
    config = json.loads((out / "config.json").read_text())
    assert config["changed"]["n_trajectories"] == 60 and config["protocol"]["epochs"] == 2


def _tiny_metrics(behavior, config=None, epochs=40):
    ds = build_dataset(behavior, 300, seed=0, config=config, progress=False, use_cache=False)
    model, _ = train_vae(ds.trajectories, dataclasses.replace(TINY_VAE, epochs=epochs),
                         progress=False)
    return evaluate_behavior(model, ds, n_prior=300, n_recon=30, n_targets=50)


def test_centring_metrics_exist_and_can_fail(cache):
    grasp = _tiny_metrics("grasp", epochs=12)
    assert 0 <= grasp["prior_in_region_fraction"] <= 1
    assert np.isfinite(grasp["zero_latent_offset_cm"]) and grasp["zero_latent_offset_cm"] >= 0
    assert "prior_hit_fraction" not in grasp
    throw = _tiny_metrics("throw")
    for key in ("prior_in_region_fraction", "prior_hit_or_close_fraction", "prior_hit_fraction"):
        assert 0 <= throw[key] <= 1
    assert throw["prior_hit_fraction"] <= throw["prior_hit_or_close_fraction"]
    # even a briefly trained VAE of these throws centres on the region (paper profile: <3 cm)
    assert throw["zero_latent_offset_cm"] < 12 and throw["prior_in_region_fraction"] > 0.6
    # a controller whose demonstrations all aim 0.35 rad further left lands beside the region
    demos = np.array(THROW_DEMONSTRATIONS)
    demos[:, 0] += 0.35
    shifted = dataclasses.replace(ThrowBlindConfig(), demonstrations=tuple(map(tuple, demos)))
    off = _tiny_metrics("throw", shifted)
    assert off["zero_latent_offset_cm"] > throw["zero_latent_offset_cm"] + 15
    assert off["prior_in_region_fraction"] < throw["prior_in_region_fraction"] - 0.3
    # the same figures on the robot: measured there (not copied), and shifted the same way
    for m in (grasp, throw, off):
        assert 0 <= m["prior_in_region_fraction_robot"] <= 1
        assert np.isfinite(m["zero_latent_offset_cm_robot"])
    assert throw["zero_latent_offset_cm_robot"] != throw["zero_latent_offset_cm"]
    assert off["zero_latent_offset_cm_robot"] > throw["zero_latent_offset_cm_robot"] + 15
