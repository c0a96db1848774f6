"""The behaviour-model study: its measures on cases with a known answer, the PCA baseline, the
reaching factors, and the stage's tables (docs/behavior-study.md)."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
import torch

from dppt.behavior.linear import fit_linear
from dppt.behavior.measures import (
    dci_disentanglement,
    knn_radii,
    local_linearity,
    precision_recall,
)
from dppt.behavior.vae import VAEConfig, decode
from dppt.experiments.reach_episodes import normalise, target_region, trial_targets
from dppt.protocols import make_protocol
from dppt.sim import arm
from dppt.sim.tasks.reach import Reach
from dppt.stats import rank_correlation, slope_interval


# ----------------------------------------------------------------------- precision and recall
def test_samples_equal_to_the_dataset_have_precision_and_recall_1(rng):
    real = rng.standard_normal((200, 6))
    assert precision_recall(real, real.copy(), k=3) == (1.0, 1.0)


def test_a_collapsed_model_has_recall_near_0_and_full_precision(rng):
    real = rng.standard_normal((300, 4))
    collapsed = np.repeat(real[:1], 300, axis=0)  # every sample is one dataset point
    precision, recall = precision_recall(real, collapsed, k=3)
    assert precision == 1.0 and recall <= 1 / 300 + 1e-12


def test_a_model_off_the_data_has_precision_and_recall_0(rng):
    real = rng.standard_normal((150, 3))
    assert precision_recall(real, real + 100.0, k=3) == (0.0, 0.0)


def test_half_the_modes_gives_half_the_recall(rng):
    """Two far-apart clusters in the data, samples from one of them: recall 1/2, precision 1."""
    real = np.concatenate([rng.normal(0, 1, (200, 2)), rng.normal(50, 1, (200, 2))])
    precision, recall = precision_recall(real, rng.normal(0, 1, (400, 2)), k=5)
    assert precision > 0.95 and recall == pytest.approx(0.5, abs=0.05)


def test_knn_radii_exclude_the_point_itself():
    x = np.array([[0.0], [1.0], [3.0]])
    assert knn_radii(x, 1).tolist() == [1.0, 1.0, 2.0]
    with pytest.raises(ValueError, match="k must be between 1 and"):
        knn_radii(x, 3)


# -------------------------------------------------------------------------- disentanglement
def test_codes_that_are_the_factors_are_fully_disentangled(rng):
    factors = rng.standard_normal((500, 3))
    codes = factors[:, [2, 0, 1]] * np.array([3.0, -0.5, 2.0])  # permuted and rescaled
    assert dci_disentanglement(codes, factors) == pytest.approx(1.0, abs=1e-9)


def test_a_code_that_mixes_every_factor_equally_is_not_disentangled(rng):
    factors = rng.standard_normal((2000, 3))
    factors = (factors - factors.mean(0)) @ np.linalg.inv(np.linalg.cholesky(np.cov(factors.T))).T
    codes = np.column_stack([factors.sum(1), np.ones(2000)])  # a mixture and a dead unit
    assert dci_disentanglement(codes, factors) == pytest.approx(0.0, abs=1e-6)


# --------------------------------------------------------------------------- local linearity
def test_a_linear_map_has_local_linearity_1_and_its_jacobian(rng):
    a_map = rng.standard_normal((4, 3))
    anchors, directions = rng.standard_normal((5, 3)), rng.standard_normal((5, 12, 3))
    r2, jac = local_linearity(lambda a: a @ a_map.T + 7.0, anchors, directions, 0.3)
    assert r2 == pytest.approx(np.ones(5), abs=1e-12)
    assert jac == pytest.approx(np.broadcast_to(a_map, jac.shape), abs=1e-9)


def test_noise_has_local_linearity_near_0_and_a_curve_less_than_1(rng):
    anchors, directions = rng.standard_normal((40, 2)), rng.standard_normal((40, 30, 2))
    noise = np.random.default_rng(1)
    r2_noise, _ = local_linearity(lambda a: noise.standard_normal((len(a), 3)), anchors,
                                  directions, 0.5)
    r2_curve, _ = local_linearity(lambda a: np.sin(3 * a), anchors, directions, 0.5)
    assert abs(r2_noise.mean()) < 0.1 and 0.2 < np.nanmean(r2_curve) < 0.99
    with pytest.raises(ValueError, match="more neighbours"):
        local_linearity(lambda a: a, anchors, directions[:, :3], 0.5)


# ----------------------------------------------------------------------------- PCA baseline
@pytest.fixture(scope="module")
def low_rank():
    """Trajectories on a 3-D affine subspace (exactly), as a PCA of 3 components sees them."""
    g = np.random.default_rng(7)
    basis = g.standard_normal((3, arm.T * arm.N_JOINTS))
    u = 0.2 + g.standard_normal((400, 3)) @ basis
    return (u.reshape(-1, arm.T, arm.N_JOINTS) * 0.05).astype(np.float64)


def test_pca_codes_have_unit_variance_and_reconstruct_low_rank_data(low_rank):
    model = fit_linear(low_rank, VAEConfig(latent_dim=3))
    codes, logvar = model.encode(torch.as_tensor(low_rank, dtype=torch.float32))
    assert codes.var(0, unbiased=True).numpy() == pytest.approx(np.ones(3), abs=1e-3)
    assert codes.mean(0).abs().max() < 1e-4 and (logvar == 0).all()
    recon = decode(model, codes.numpy())
    assert np.abs(recon - low_rank).max() < 1e-4 * np.abs(low_rank).max()


def test_a_pca_decoder_has_local_linearity_1_in_trajectory_space(low_rank, rng):
    model = fit_linear(low_rank, VAEConfig(latent_dim=3))
    r2, _ = local_linearity(lambda a: decode(model, a).reshape(len(a), -1),
                            rng.standard_normal((6, 3)), rng.standard_normal((6, 10, 3)), 0.5)
    assert r2 == pytest.approx(np.ones(6), abs=1e-6)


def test_pca_refuses_more_components_than_the_data_have(low_rank):
    with pytest.raises(ValueError, match="latent_dim"):
        fit_linear(low_rank[:3], VAEConfig(latent_dim=5))


# ----------------------------------------------------------------------------- statistics
def test_rank_correlation_and_slope_on_known_data(rng):
    x = np.arange(20.0)
    rho, low, high = rank_correlation(x, x ** 3)  # monotone: rho 1
    assert rho == pytest.approx(1.0) and high == pytest.approx(1.0, abs=1e-5)
    slope, s_low, s_high, r2 = slope_interval(x, 2 * x + 1 + 0.01 * rng.standard_normal(20))
    assert s_low < 2 < s_high and slope == pytest.approx(2, abs=0.01) and r2 > 0.999
    assert np.isnan(rank_correlation([1, 2, 3], [1, 2, 3])[0])  # too few pairs
    rho, low, high = rank_correlation(x, rng.permutation(x))
    assert low < rho < high


# --------------------------------------------------------------------------- reaching factors
def test_smaller_regions_share_the_centre_and_the_shape():
    x0, x1, y0, y1 = Reach.region
    assert target_region(1.0) is Reach.region  # the reference arithmetic, untouched
    for area in (0.5, 0.25):
        r = target_region(area)
        assert (r[1] - r[0]) * (r[3] - r[2]) == pytest.approx(area * (x1 - x0) * (y1 - y0))
        assert (r[0] + r[1], r[2] + r[3]) == pytest.approx((x0 + x1, y0 + y1))
        training, novel = trial_targets(0, 1, 25, r)
        targets = np.concatenate([training, novel])
        assert (targets[:, 0] >= r[0]).all() and (targets[:, 0] <= r[1]).all()
        assert (targets[:, 1] >= r[2]).all() and (targets[:, 1] <= r[3]).all()
        assert np.abs(normalise(targets, r)).max() <= 1.0
    with pytest.raises(ValueError, match="area"):
        target_region(0.0)


# ---------------------------------------------------------------------------------- the stage
KNOBS = {"latent_dims": [2], "draws": 1, "linear_latent_dims": [2], "region_areas": [1.0, 0.25],
         "init_stds": [1.0]}


def test_the_family_and_its_trials(model_cache):
    from dppt.behavior.model import behavior_model
    from dppt.experiments import behavior_study as study
    from dppt.reproduce.stages import STAGES

    p = make_protocol("behavior_study", "tiny")
    models = study.family(p)
    assert list(models) == ["vae_z2_b0.02", "vae_z2_b0.05", "vae_z2_b0.125", "vae_z5_b0.02",
                            "vae_z5_b0.05", "vae_z5_b0.125", "vae_z5_b0.05_draw1", "pca_z5"]
    # today's VAE is the behaviour stage's model: Table I's, not a retrained one
    assert models[study.REFERENCE] == behavior_model("grasp", "tiny")
    assert models["pca_z5"].kind == "pca" and models["vae_z5_b0.05_draw1"].vae.seed != 0
    trials = STAGES["behavior_study"].plan(p)
    table1 = {t.key for t in STAGES["reaching"].plan(make_protocol("reaching", "tiny"))}
    shared = [t for t in trials if t.key in table1]
    # today's VAE's trials (2 searches x 2 rewards x 2 trials) and the reference factor cell
    assert shared and all(t.stage == "reaching" for t in shared)
    assert {t.config.behavior for t in shared} == {models[study.REFERENCE]}
    assert len({t.key for t in shared}) == 2 * 2 * p.trials


@pytest.fixture(scope="module")
def study_run(model_cache, tmp_path_factory):
    """The tiny study with ``KNOBS`` run once in a cache of its own: ``(cache, out, output)``."""
    from dppt.reproduce.runner import run_stage

    root = tmp_path_factory.mktemp("behavior_study")
    shutil.copytree(model_cache, root / "cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(root / "cache"))
        output = run_stage("behavior_study", "tiny", out=root / "out", jobs=1, progress=False,
                           **KNOBS)
    return root / "cache", root / "out", output


def test_a_shared_trial_records_the_models_table1_records(study_run, monkeypatch):
    """A Table I trial the study shares is dispatched with the same model digests as the
    reaching stage's, so neither stage mistakes the other's record for a stale one; so is a
    trial of a VAE the study trained itself."""
    from dppt.reproduce.stages import STAGES

    monkeypatch.setenv("DPPT_CACHE", str(study_run[0]))
    study, extra = STAGES["behavior_study"].prepare(
        STAGES["behavior_study"].plan(make_protocol("behavior_study", "tiny", **KNOBS)))
    reaching, _ = STAGES["reaching"].prepare(
        STAGES["reaching"].plan(make_protocol("reaching", "tiny")))
    table1 = {t.key: t.models for t in reaching}
    shared = [t for t in study if t.key in table1]
    assert shared and all(t.models == table1[t.key] and t.models["vae"] for t in shared)
    assert all(t.models is None for t in study if t.deps["vae"].startswith("pca-"))
    assert all(t.models["vae"] for t in study if t.deps["vae"].startswith("vae-"))
    assert extra["models"]["trained"] == 0  # the run trained them before recording its trials


def test_the_stage_writes_one_row_per_model_and_per_factor_trial(study_run, monkeypatch):
    from dppt.experiments import behavior_study as study
    from dppt.reproduce.runner import run_stage

    cache, out, output = study_run
    assert output.provenance["models"]["trained"] == 3  # the three latent-2 VAEs
    models = pd.read_csv(out / "models.csv")
    assert models["model"].tolist() == ["vae_z2_b0.02", "vae_z2_b0.05", "vae_z2_b0.125",
                                        "pca_z2"]
    assert set(study.MEASURES) <= set(models)
    for search in ("trpo", "more"):
        for reward in ("continuous", "discrete"):
            c = study.score_column(search, reward)
            assert (models[c + "_low"] <= models[c]).all()
            assert (models[c] <= models[c + "_high"]).all()
    # the PCA decoder is linear: its trajectory-space linearity is 1, its units all active
    pca = models.set_index("model").loc["pca_z2"]
    assert pca.local_linearity_trajectory == pytest.approx(1.0, abs=1e-6)
    assert pca.active_units == 2
    factors = pd.read_csv(out / "reaching_factors.csv")
    p = output.protocol
    assert len(factors) == len(p.region_areas) * len(p.init_stds) * p.trials
    assert sorted(set(factors.region_area)) == [0.25, 1.0]
    # each model's scores are the mean over its trials of the evaluation rows
    ev = pd.read_csv(out / "evaluation.csv")
    row = ev[(ev.model == "pca_z2") & (ev.algorithm == "trpo") & (ev.reward_type == "continuous")
             & (ev.targets == "novel") & (ev.eval_reward == "continuous")]
    assert len(row) == p.trials and pca.trpo_continuous == pytest.approx(row.mean_reward.mean(),
                                                                rel=1e-4)  # CSVs are rounded
    corr = pd.read_csv(out / "correlations.csv")
    assert len(corr) == len(study.MEASURES) * len(p.policy_searches)
    assert {"measures_vs_score.png", "table.md", "reading.md"} <= {f.name for f in out.iterdir()}
    assert "| pca_z2 | pca | 2 |" in (out / "table.md").read_text()
    assert "Strongest rank correlation" in (out / "reading.md").read_text()
    # resumable: run again, every trial (those of the VAEs it trained included) is cached
    monkeypatch.setenv("DPPT_CACHE", str(cache))
    again = run_stage("behavior_study", "tiny", out=out, jobs=1, progress=False, **KNOBS)
    assert again.sweep.ran == 0 and again.sweep.cached == len(output.sweep.trials)
