"""The model-draw study: training draws of the layers, their runs, and the draws x seeds
decomposition (docs/design.md §11)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dppt.protocols import DRAW_SEED_STRIDE, make_protocol
from dppt.stats import crossed_components, t_interval


# ------------------------------------------------------------------------------ statistics
def table(draw_sd: float, seed_sd: float, noise_sd: float, shape=(3, 10), seed=0):
    """A draws x seeds table with the given spreads about a mean of 1."""
    rng = np.random.default_rng(seed)
    d, s = shape
    return (1.0 + rng.normal(0, draw_sd, (d, 1)) + rng.normal(0, seed_sd, (1, s))
            + rng.normal(0, noise_sd, (d, s)))


def test_crossed_components_recover_the_draw_and_seed_spread():
    """Over many draws and seeds the estimates approach the true standard deviations."""
    c = crossed_components(table(0.3, 0.2, 0.1, shape=(400, 400)))
    assert c.draw_sd == pytest.approx(0.3, rel=0.1)
    # the pooled within-draw sd over seeds holds the seed and the residual terms
    assert c.seed_sd == pytest.approx(np.hypot(0.2, 0.1), rel=0.05)
    assert c.draw_p < 1e-6


def test_no_draw_effect_is_not_detected_and_a_large_one_is():
    quiet = [crossed_components(table(0.0, 0.3, 0.1, seed=k)).draw_p for k in range(200)]
    assert 0.02 < np.mean(np.array(quiet) < 0.05) < 0.1  # the test's size, about 5 %
    assert crossed_components(table(1.0, 0.3, 0.1)).draw_p < 1e-4


def test_interval_over_draws_covers_what_one_draws_interval_misses():
    """With a real draw effect, the t interval over one draw's seeds covers the mean over
    draws far less often than 95 %; the crossed interval keeps its level."""
    truth = 1.0
    seed_only, spanning = [], []
    for k in range(300):
        y = table(0.3, 0.2, 0.1, shape=(3, 10), seed=k)
        low, high = t_interval(y[0])
        seed_only.append(low <= truth <= high)
        c = crossed_components(y)
        spanning.append(c.low <= truth <= c.high)
    assert np.mean(seed_only) < 0.8
    assert np.mean(spanning) > 0.9


def test_crossed_components_need_two_draws_and_two_seeds():
    with pytest.raises(ValueError, match="at least 2 draws and 2 seeds"):
        crossed_components(np.ones((1, 5)))


# ----------------------------------------------------------------------------- the layers
def test_a_training_draw_keeps_the_dataset_and_changes_the_networks():
    from dppt.behavior.dataset import dataset_key
    from dppt.behavior.model import behavior_model
    from dppt.behavior.model import model_key as vae_key
    from dppt.perception.model import model_key, perception_model

    reference, again = behavior_model("grasp", "tiny"), behavior_model(
        "grasp", make_protocol("behavior", "tiny", draw=0))
    other = behavior_model("grasp", make_protocol("behavior", "tiny", draw=2))
    assert again == reference  # draw 0 is the reference model
    assert other.seed == reference.seed  # the same dataset...
    assert dataset_key("grasp", other.n_trajectories, other.seed) == dataset_key(
        "grasp", reference.n_trajectories, reference.seed)
    assert other.vae.seed == reference.vae.seed + 2 * DRAW_SEED_STRIDE  # ...other networks
    assert vae_key(other) != vae_key(reference)

    paper = model_key(*perception_model("paper", "tiny"))
    drawn = perception_model("paper", make_protocol("perception", "tiny", draw=1))
    assert model_key(*drawn)["dataset"] == paper["dataset"]
    assert model_key(*drawn)["train"] != paper["train"]
    assert drawn[1].seed == DRAW_SEED_STRIDE


def test_draw_zero_runs_and_layer_trials_are_the_other_stages_own():
    """Draw 0 of the study is Table II's runs and the layer stages' trials, key for key (so
    ``make reproduce`` computes them once); the other draws are new trials."""
    from dppt.experiments.draws import draw_of
    from dppt.reproduce.stages import STAGES

    draws = STAGES["draws"]
    trials, _ = draws.dependencies(draws.plan(make_protocol("draws", "tiny")))
    own = {}
    for name in ("behavior", "perception", "robot_tasks"):
        planned, _ = STAGES[name].dependencies(STAGES[name].plan(make_protocol(name, "tiny")))
        own.update({t.key: t for t in planned})
    shared = [t for t in trials if t.key in own]
    new = [t for t in trials if t.key not in own]
    p = make_protocol("draws", "tiny")
    n_runs = len(p.policy_searches) * len(p.regimes) * len(p.tasks) * p.seeds
    # draw 0: the VAEs, the paper f_p and the runs of the seeds Table II has (1 in tiny)
    table2_seeds, layers = make_protocol("robot_tasks", "tiny").seeds, len(p.tasks) + 1
    assert len(shared) == layers + n_runs // p.seeds * table2_seeds
    assert {t.stage for t in shared} == {"behavior", "perception", "robot_tasks"}
    assert len(new) == (p.draws - 1) * (layers + n_runs) + n_runs // p.seeds * (
        p.seeds - table2_seeds)
    # draw 0's seeds beyond Table II's are robot-task runs too (what more seeds would run)
    assert {t.stage for t in new if draw_of(t.config) == 0} <= {"robot_tasks"}
    assert all(t.stage == "draws" for t in new if draw_of(t.config) > 0)
    # every draw's run names its own models
    runs = [t for t in trials if "perception" in (t.deps or {})]
    assert len({str(t.deps["perception"]) for t in runs}) == p.draws
    assert len({t.deps["vae"] for t in runs}) == p.draws * len(p.tasks)


# -------------------------------------------------------------------------------- the stage
def test_draws_stage_writes_the_documented_tables(tiny_reproduction):
    """The draws stage of conftest's shared tiny reproduction (trpo, grasp, paper regime)."""
    from dppt.reproduce import STAGES

    if reason := STAGES["draws"].missing():
        pytest.skip(f"draws stage: {reason}")
    out = tiny_reproduction[0] / "results" / "draws"
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted(["config.json", "provenance.json", "runs.csv", "per_draw.csv",
                            "spread.csv", "layers.csv", "draws.png", "reading.md"])
    runs = pd.read_csv(out / "runs.csv")
    p = make_protocol("draws", "tiny")
    assert sorted(set(runs.draw)) == list(range(p.draws))
    assert sorted(set(runs.seed)) == list(range(p.seeds))
    assert set(runs.distractors) == {"none", "known", "unknown", "benchmark"}
    spread = pd.read_csv(out / "spread.csv")
    assert len(spread) == 4 and (spread.draws == p.draws).all() and (spread.seeds == 2).all()
    # the crossed decomposition of each cell's draws x seeds table, as dppt.stats computes it
    cell = spread.iloc[0]
    frame = runs[(runs.task == cell.task) & (runs.regime == cell.regime)
                 & (runs.distractors == cell.distractors)]
    y = frame.pivot(index="draw", columns="seed", values="mean_reward").to_numpy()
    c = crossed_components(y)
    assert (cell.ci_low, cell.ci_high, cell.draw_sd) == pytest.approx(  # the csvs are rounded
        (c.low, c.high, c.draw_sd), rel=1e-4)
    layers = pd.read_csv(out / "layers.csv")
    assert set(layers.layer) == {"behaviour (grasp)", "perception (paper)"}
    assert (layers.groupby("layer").draw.apply(sorted) == pd.Series(
        [list(range(p.draws))] * 2, index=["behaviour (grasp)", "perception (paper)"])).all()
    reading = (out / "reading.md").read_text()
    assert "grasping, paper regime (±3 cm), trpo" in reading
