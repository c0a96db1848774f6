"""Perception dataset, evaluation and ``dppt train-perception`` (paper Sec. II-A, III-A;
docs/design.md §6, §10).

Everything renders the real ``robot`` world at tiny sizes; the caches go to a temporary folder.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dppt.perception.dataset import DatasetConfig, build_dataset, render_dataset
from dppt.perception.frames import (
    VariantRenderer,
    composite,
    finish_input,
    resized_uint8,
    target_image,
)
from dppt.perception.model import perception_model
from dppt.perception.objects import (
    COLOUR_EXCLUSION,
    excluded_colours,
    procedural_objects,
    robust_colours,
)
from dppt.protocols import make_protocol
from dppt.seeding import ROBUST_POOL_STREAM
from dppt.sim.tasks.base import Scene

TINY = DatasetConfig(n_base=3, n_variants=3)
OBJECT = np.array([0.5, 0.2, 0.4])  # in the grasp region
#: two known distractors that the overhead camera sees, clear of the object
NEAR = (("known_0", (0.55, 0.4)), ("known_2", (0.75, 0.05)))


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DPPT_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def renderer():
    with VariantRenderer(TINY) as r:
        yield r


def test_composite_never_puts_distractor_pixels_into_the_target(renderer):
    frames = renderer.frames("grasp", OBJECT, NEAR, mask=True)
    mask = frames.mask
    comp = composite(frames.clean, frames.distractor_frame, mask)
    assert mask.sum() > 200  # the distractors are in view
    # Outside the mask the input is the clean frame; inside, the distractor frame; and since
    # the renderer has no shadows that composite is exactly the physical render.
    np.testing.assert_array_equal(comp[~mask], frames.clean[~mask])
    np.testing.assert_array_equal(comp[mask], frames.distractor_frame[mask])
    np.testing.assert_array_equal(comp, frames.distractor_frame)
    assert (comp[mask] != frames.clean[mask]).any(axis=-1).mean() > 0.9
    # The target comes from the clean frame only: identical to a scene without distractors,
    # and different from what the composite would give.
    np.testing.assert_array_equal(frames.composite, comp)  # the dataset's input
    alone = renderer.frames("grasp", OBJECT, (), mask=True)
    assert not alone.mask.any()
    np.testing.assert_array_equal(target_image(frames.clean), target_image(alone.clean))
    assert np.abs(target_image(comp) - target_image(frames.clean)).max() > 0.05


def test_dataset_targets_are_clean_renders_of_the_displaced_object(renderer, cache):
    data = build_dataset(TINY, progress=False)
    assert len(data) == 9 and data.n_distractors.max() >= 1
    shown = 0
    for i in range(len(data)):
        posture = ("grasp", "throw")[data.posture_ids[i]]
        clean = renderer.frames(posture, data.object_pos[i], ()).clean
        np.testing.assert_array_equal(data.targets[i], target_image(clean))
        if data.n_distractors[i]:
            shown += not np.array_equal(data.images[i], resized_uint8(clean))
        else:
            np.testing.assert_array_equal(data.images[i], resized_uint8(clean))
    assert shown >= 1  # some composites really carry distractors
    # The object is displaced by at most max_shift_px (pixels) from its base position.
    for b in range(TINY.n_base):
        pix = data.object_pixel[data.sequence_ids == b]
        assert np.linalg.norm(pix - pix.mean(0), axis=1).max() <= 2 * TINY.max_shift_px + 0.1


@pytest.mark.parametrize("task_name", ["grasp", "throw"])
def test_input_pipeline_equals_the_camera_pipeline(renderer, tasks, task_name):
    task = tasks(task_name, "robot")
    scene = task.make_scene(11)
    frames = renderer.frames(task_name, scene.object_pos, ())
    got = finish_input(resized_uint8(frames.composite), renderer.noise_std, 4321)
    np.testing.assert_allclose(got, task.observe(scene, seed=4321).image, atol=1e-6, rtol=0)
    # ...and through a whole dataset: no displacement, no distractors, the stored noise seed.
    data = render_dataset(DatasetConfig(n_base=2, n_variants=2, max_shift_px=0.0,
                                        min_distractors=0, max_distractors=0), progress=False)
    assert set(data.posture_ids) == {0, 1}  # throw-region variants alternate arm postures
    for i in range(len(data)):
        if ("grasp", "throw")[data.posture_ids[i]] != task_name:
            continue
        obs = task.observe(Scene(0, data.object_pos[i]), seed=int(data.noise_seeds[i]))
        np.testing.assert_allclose(data.inputs()[i].permute(1, 2, 0).numpy(), obs.image,
                                   atol=1e-6, rtol=0)
        np.testing.assert_allclose(data.object_pixel[i], obs.object_pixel, atol=1e-9)


def test_same_seed_same_dataset_other_seed_other_dataset():
    a, b = (render_dataset(TINY, progress=False) for _ in range(2))
    c = render_dataset(DatasetConfig(n_base=3, n_variants=3, seed=1), progress=False)
    assert a.content_hash == b.content_hash != c.content_hash
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.targets, b.targets)
    assert not np.array_equal(a.object_pos, c.object_pos)


def test_dataset_cache_is_reused_for_the_same_config_and_rebuilt_for_another(cache):
    first = build_dataset(TINY, progress=False)
    again = build_dataset(TINY, progress=False)
    other = build_dataset(DatasetConfig(n_base=3, n_variants=3, max_shift_px=2.0),
                          progress=False)
    assert (first.cached, again.cached, other.cached) == (False, True, False)
    assert again.content_hash == first.content_hash != other.content_hash
    np.testing.assert_array_equal(again.images, first.images)
    assert again.seconds == first.seconds  # the build time is kept with the cache
    assert len(list((cache / "perception").glob("dataset-*.npz"))) == 2


def test_robust_family_is_disjoint_from_unknown_and_renders(renderer):
    avoid = excluded_colours()
    assert len(avoid) >= 6  # four unknown bodies (six geoms) and the object
    objects = procedural_objects(64, 0, robust_colours(64, 0.0, avoid), stream=ROBUST_POOL_STREAM)
    colours = [p["rgba"][:3] for o in objects for p in o["parts"]]
    colours += [p["texture"]["rgb2"] for o in objects for p in o["parts"] if "texture" in p]
    gaps = np.linalg.norm(np.array(colours)[:, None] - avoid[None], axis=-1)
    assert gaps.min() > COLOUR_EXCLUSION
    assert {p["type"] for o in objects for p in o["parts"]} >= {"box", "sphere", "capsule"}
    assert any("texture" in p for o in objects for p in o["parts"])
    config = DatasetConfig(variant="robust", n_base=3, n_variants=2, n_procedural=8)
    with VariantRenderer(config) as robust:
        # The MjSpec-built model renders the original scene identically...
        clean = robust.frames("grasp", OBJECT, ()).clean
        np.testing.assert_array_equal(clean, renderer.frames("grasp", OBJECT, ()).clean)
        # ...and its procedural bodies are distractors with exact masks.
        frames = robust.frames("grasp", OBJECT, (("robust_3", (0.55, 0.4)),), mask=True)
        assert frames.mask.sum() > 50
        np.testing.assert_array_equal(frames.composite[~frames.mask], clean[~frames.mask])
        np.testing.assert_array_equal(
            composite(frames.clean, frames.distractor_frame, frames.mask), frames.composite)


def test_bad_config_names_the_parameter():
    with pytest.raises(ValueError, match="variant must be one of"):
        DatasetConfig(variant="fancy")
    with pytest.raises(ValueError, match="max_distractors"):
        DatasetConfig(max_distractors=5)
    with pytest.raises(ValueError, match="base_groups"):
        DatasetConfig(base_groups=(("grasp", "reach"),))
    with pytest.raises(ValueError, match="profile must be one of"):
        make_protocol("perception", "huge")
    with pytest.raises(ValueError, match="variant must be one of"):
        perception_model("fancy", "tiny")
    with pytest.raises(ValueError, match=r"variants must be among \('paper', 'robust'\)"):
        make_protocol("perception", "tiny", variants=["fancy"])
    with pytest.raises(ValueError, match="n_base must be .*, got 0"):
        make_protocol("perception", "tiny", n_base=0)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['n_images'\]"):
        make_protocol("perception", "tiny", n_images=16)


def test_train_perception_tiny_writes_the_documented_json(tmp_path, cache, capsys):
    from dppt.cli import build_parser, main
    from dppt.perception.dataset import build_dataset
    from dppt.perception.model import checkpoint_stem, load_perception
    from dppt.perception.results import train_perception

    protocol = make_protocol("perception", "tiny")
    out = tmp_path / "results"
    record = train_perception("paper", protocol, out, progress=False)
    saved = json.loads((out / "paper.json").read_text())
    for key in ("position_error_cm", "recon_loss", "dataset_seconds", "train_seconds",
                "variant", "profile", "git_commit", "position_error_p90_cm", "temperature"):
        assert key in saved, key
    assert set(saved["position_error_cm"]) == {"none", "known", "unknown", "benchmark"}
    # the held-out benchmark: per condition and colour bin, the three summary figures
    summary = saved["distractors"]
    assert {"none", "known", "unknown", "benchmark"} <= set(summary)
    assert any(k.startswith("benchmark:") for k in summary)
    for figures in summary.values():
        assert set(figures) == {"median_cm", "p90_cm", "share_over_3cm"}
        assert 0.0 <= figures["share_over_3cm"] <= 1.0
        assert figures["median_cm"] <= figures["p90_cm"] + 1e-9
    errors = np.array(saved["errors_cm"]["benchmark"])
    assert summary["benchmark"]["share_over_3cm"] == pytest.approx(np.mean(errors > 3.0),
                                                                   abs=1e-4)
    assert (out / "paper_benchmark_failures.png").stat().st_size > 1000
    assert all(np.isfinite(v) and v >= 0 for v in saved["position_error_cm"].values())
    assert saved["variant"] == "paper" and saved["profile"] == "tiny"
    assert saved["n_train_images"] == protocol.n_base * protocol.n_variants
    assert saved["eval_config"]["n_fit"] == protocol.n_fit
    assert saved["recon_loss"]["none"] > 0
    assert (out / "fig8_feature_points_paper.png").stat().st_size > 1000
    assert (out / "paper_dataset.png").stat().st_size > 1000
    assert not list(out.glob("*.pt")) and not list(out.glob("*.npz"))  # caches stay in cache
    assert not (record["dataset_cached"] or record["train_cached"])
    again = train_perception("paper", protocol, out, progress=False)
    assert again["dataset_cached"] and again["train_cached"]
    assert again["position_error_cm"] == record["position_error_cm"]  # same checkpoint
    # the robot tasks load the model this command evaluated (its cache file), not another one
    data_config, train_config = perception_model("paper", "tiny")
    assert data_config.n_images == protocol.n_base * protocol.n_variants
    stem = checkpoint_stem("paper", train_config,
                           build_dataset(data_config, progress=False).content_hash)
    before = stem.with_suffix(".pt").stat().st_mtime_ns
    model = load_perception("paper", "tiny")
    assert stem.with_suffix(".pt").stat().st_mtime_ns == before  # loaded, not retrained
    assert model.config == train_config.model
    assert train_config.model.initial_temperature == record["train_config"]["model"][
        "initial_temperature"] == protocol.initial_temperature
    # the command runs the stage: the same model and evaluation, the stage's tables beside it
    stage_out = tmp_path / "stage"
    assert main(["train-perception", "--profile", "tiny", "--variants", "paper", "--out",
                 str(stage_out), "--no-progress"]) == 0
    assert f"wrote {stage_out}" in capsys.readouterr().out
    staged = json.loads((stage_out / "paper.json").read_text())
    assert staged["position_error_cm"] == record["position_error_cm"] and staged["train_cached"]
    assert {"fig8_feature_points_paper.png", "paper_dataset.png", "summary.csv", "config.json",
            "provenance.json", "benchmark.json"} <= {p.name for p in stage_out.iterdir()}
    bench = json.loads((stage_out / "benchmark.json").read_text())
    assert bench == {"paper": staged["distractors"]}  # {variant: {condition: figures}}
    config = json.loads((stage_out / "config.json").read_text())
    assert config["stage"] == "perception" and config["changed"]["variants"] == ["paper"]
    args = build_parser().parse_args(["train-perception", "--profile", "tiny", "--variants",
                                      "robust", "--epochs", "3", "--out", str(out)])
    assert (args.profile, args.variants, args.epochs) == ("tiny", ["robust"], 3)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train-perception", "--profile", "huge"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train-perception", "--variants", "fancy"])
