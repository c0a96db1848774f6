"""Spatial autoencoder, its training loop, checkpoints and read-out (paper Sec. II-A, III-A;
docs/design.md §6, §10).

The tracking test uses its own numpy-rendered scene, no MuJoCo: a yellow disc moving over a
noisy table with random coloured distractor squares, 200×200, target = the clean image.
"""

from __future__ import annotations

import dataclasses

import matplotlib
import numpy as np
import pytest
import torch

from dppt.checkpoint import CheckpointError
from dppt.io import write_artefact
from dppt.perception import (
    PerceptionTrainConfig,
    SpatialAutoencoder,
    SpatialAutoencoderConfig,
    encode_images,
    feature_pixels,
    feature_points_figure,
    fit_readout,
    load_spatial_autoencoder,
    measure_train_ratio,
    readout_error_cm,
    save_spatial_autoencoder,
    spatial_soft_argmax,
    train_spatial_autoencoder,
)
from dppt.perception import train as train_module
from dppt.perception.spatial_autoencoder import SpaceToDepthConv2d
from dppt.perception.train import (
    _stored_bf16,
    epoch_order,
    missed_object_cm,
    smoothness_penalty,
)

matplotlib.use("Agg")

SIZE, METRES_PER_PIXEL, RADIUS = 200, 0.004, 11.0
SMALL = SpatialAutoencoderConfig(image_size=48, decoder_hidden=(32, 64), recon_size=12)


def render(centres: np.ndarray, rng: np.random.Generator, distractors: bool):
    """Images [N, 200, 200, 3] in [0, 1], clean 60×60 grayscale targets, positions in m."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    sample = ((np.arange(60) + 0.5) * SIZE / 60).astype(int)
    table = np.array([0.35, 0.3, 0.25], np.float32)
    images = np.empty((len(centres), SIZE, SIZE, 3), np.float32)
    targets = np.empty((len(centres), 60, 60), np.float32)
    for i, (cx, cy) in enumerate(centres):
        image = table + 0.06 * rng.standard_normal((SIZE, SIZE, 3)).astype(np.float32)
        for _ in range(rng.integers(1, 5) if distractors else 0):
            side = rng.integers(10, 26)
            x0, y0 = rng.integers(0, SIZE - side, 2)
            image[y0:y0 + side, x0:x0 + side] = rng.uniform(0, 1, 3)
        disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= RADIUS**2
        image[disc] = (0.95, 0.85, 0.1)
        images[i] = image
        targets[i] = np.where(disc, 0.8, table.mean())[np.ix_(sample, sample)]
    return images, torch.from_numpy(targets), np.asarray(centres) * METRES_PER_PIXEL


def centred(images: np.ndarray, mean: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(images - mean).permute(0, 3, 1, 2).contiguous()


@pytest.fixture(scope="module")
def scene():
    """8 sequences of 24 frames of a disc moving ~3 px/frame, plus fresh fit/eval frames."""
    rng = np.random.default_rng(0)
    centres, ids = [], []
    for seq in range(8):
        pos, vel = rng.uniform(30, 170, 2), rng.normal(0, 3, 2)
        for _ in range(24):
            pos = np.clip(pos + vel, 20, 180)
            centres.append(pos.copy())
            ids.append(seq)
    images, targets, _ = render(np.array(centres), rng, distractors=True)
    mean = images.mean(axis=(0, 1, 2))
    fit_images, _, fit_pos = render(rng.uniform(20, 180, (48, 2)), rng, distractors=False)
    eval_images, _, eval_pos = render(rng.uniform(20, 180, (48, 2)), rng, distractors=True)
    return {"inputs": centred(images, mean), "targets": targets, "ids": np.array(ids),
            "fit": (centred(fit_images, mean), fit_pos),
            "eval": (centred(eval_images, mean), eval_pos)}


def test_soft_argmax_finds_peaks_column_is_x_row_is_y():
    h, w = 9, 13  # not square, so a swapped x/y cannot pass
    maps = torch.zeros(2, 3, h, w)
    peaks = [(0, 0), (8, 12), (2, 9)]  # (row, column) per channel
    for c, (row, col) in enumerate(peaks):
        maps[:, c, row, col] = 10.0
    points = spatial_soft_argmax(maps, torch.tensor(0.05)).view(2, 3, 2)
    expected = torch.tensor([[-1 + 2 * col / (w - 1), -1 + 2 * row / (h - 1)]
                             for row, col in peaks])
    torch.testing.assert_close(points, expected.expand(2, 3, 2), atol=1e-5, rtol=0)
    # A uniform map sits at the centre; a per-channel temperature is accepted.
    flat = spatial_soft_argmax(torch.zeros(1, 2, h, w), torch.tensor([1.0, 0.5]))
    torch.testing.assert_close(flat, torch.zeros(1, 4), atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match=r"\[B, C, H, W\]"):
        spatial_soft_argmax(torch.zeros(3, h, w), 1.0)


def test_model_shapes_and_bad_input():
    config = SpatialAutoencoderConfig()
    assert (config.n_features, config.feature_map_size) == (16, 43)
    model = SpatialAutoencoder(config).eval()
    features, recon = model(torch.randn(2, 3, 200, 200))
    assert features.shape == (2, 16) and recon.shape == (2, 60, 60)
    assert features.abs().max() <= 1.0
    with pytest.raises(ValueError, match=r"images must be \[B, 3, 200, 200\]"):
        model.encode(torch.randn(2, 3, 100, 100))
    with pytest.raises(ValueError, match="conv_kernels"):
        SpatialAutoencoderConfig(conv_kernels=(3, 3))


@pytest.mark.parametrize("kernel, stride, channels, size", [(8, 4, 3, 200), (8, 4, 3, 203),
                                                          (4, 2, 5, 31), (6, 3, 2, 20)])
def test_space_to_depth_form_equals_the_strided_convolution(kernel, stride, channels, size):
    torch.manual_seed(0)
    conv = SpaceToDepthConv2d(channels, 6, kernel, stride).double()
    images = torch.randn(3, channels, size, size, dtype=torch.float64)
    want = conv(images)
    for c, x in ((conv, images), (conv.to(memory_format=torch.channels_last),
                                  images.contiguous(memory_format=torch.channels_last))):
        blocks = c.to_blocks(x)
        assert blocks.shape == (3, stride**2 * channels, size // stride, size // stride)
        assert blocks.is_contiguous(memory_format=torch.channels_last)
        torch.testing.assert_close(c.forward_blocks(blocks), want, rtol=0, atol=1e-12)


def test_only_unpadded_strided_convolutions_have_a_space_to_depth_form():
    assert SpaceToDepthConv2d(3, 4, 8, 4).block == 4
    for args in ((5, 2), (3, 1), (8, 4, 1)):  # stride not dividing, no stride, padding
        conv = SpaceToDepthConv2d(3, 4, *args)
        assert conv.block is None
        with pytest.raises(ValueError, match="no space-to-depth form"):
            conv.to_blocks(torch.zeros(1, 3, 16, 16))


def test_blocked_encoding_equals_the_plain_one_and_the_decoder_ignores_autocast():
    model = SpatialAutoencoder(SpatialAutoencoderConfig()).double().eval()
    images = torch.randn(2, 3, 200, 200, dtype=torch.float64)
    features = model.encode(images)
    torch.testing.assert_close(model.encode(model.to_blocks(images), blocked=True), features,
                               rtol=0, atol=1e-12)
    model = model.float()
    features = features.float()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        recon = model.decode(features)
    assert recon.dtype == torch.float32  # the decoder runs in float32 under bf16 autocast
    assert torch.equal(recon, model.decode(features))


def test_bf16_training_stores_the_first_layer_blocks_in_chunks():
    model = SpatialAutoencoder(SpatialAutoencoderConfig())
    images = torch.randn(5, 3, 200, 200)
    want = model.to_blocks(images.to(torch.bfloat16)).permute(0, 2, 3, 1)
    for chunk in (2, 256):
        stored = _stored_bf16(model, images, blocked=True, chunk=chunk)
        assert stored.dtype == torch.bfloat16 and stored.is_contiguous()
        assert torch.equal(stored, want)
    plain = _stored_bf16(model, images, blocked=False, chunk=2)
    assert torch.equal(plain, images.permute(0, 2, 3, 1).to(torch.bfloat16))


def test_feature_pixels_maps_minus_one_and_one_to_the_extent():
    lo, hi = SpatialAutoencoderConfig().pixel_extent
    assert 0 < lo < hi < 199  # valid convolutions: the last map's centres are inset
    pix = feature_pixels(np.array([-1.0, -1.0, 1.0, 0.0]), (lo, hi))
    np.testing.assert_allclose(pix, [[lo, lo], [hi, (lo + hi) / 2]])


def test_checkpoint_round_trip_and_validation(tmp_path):
    torch.manual_seed(0)
    model = SpatialAutoencoder(SMALL)
    model.train()(torch.randn(4, 3, 48, 48))  # move the batch-norm running statistics
    model.eval()
    stem = tmp_path / "sae"
    save_spatial_autoencoder(stem, model, data_hash="abc")
    x = torch.randn(3, 3, 48, 48)
    for loaded in (load_spatial_autoencoder(stem), load_spatial_autoencoder(stem, SMALL, "abc")):
        assert not loaded.training
        for a, b in zip(model(x), loaded(x), strict=True):
            assert torch.equal(a, b)
    with pytest.raises(CheckpointError, match="initial_temperature"):
        load_spatial_autoencoder(stem, dataclasses.replace(SMALL, initial_temperature=0.5))
    with pytest.raises(CheckpointError, match="data"):
        load_spatial_autoencoder(stem, SMALL, data_hash="other")
    state = torch.load(stem.with_suffix(".pt"))
    state["decoder.0.weight"] = torch.zeros(5, 5)
    torch.save(state, stem.with_suffix(".pt"))  # another file, its digest not updated: corrupt
    with pytest.raises(CheckpointError, match=r"cannot read checkpoint file .*sae\.pt.*sha256"):
        load_spatial_autoencoder(stem)
    write_artefact(stem.with_suffix(".pt"), lambda p: torch.save(state, p))  # with its digest
    with pytest.raises(CheckpointError, match="shapes differ.*decoder.0.weight"):
        load_spatial_autoencoder(stem)


def test_same_seed_same_weights_other_seed_other_weights():
    rng = np.random.default_rng(1)
    inputs = torch.from_numpy(rng.standard_normal((24, 3, 48, 48)).astype(np.float32))
    targets = torch.from_numpy(rng.uniform(size=(24, 12, 12)).astype(np.float32))
    ids = np.arange(24) // 6

    def weights(seed: int) -> list[torch.Tensor]:
        config = PerceptionTrainConfig(model=SMALL, epochs=2, batch_size=8, seed=seed)
        model, history = train_spatial_autoencoder(inputs, targets, ids, config, progress=False)
        assert len(history["recon_loss"]) == 2 and history["steps"] == 6
        return list(model.state_dict().values())

    first, again, other = weights(3), weights(3), weights(4)
    assert all(torch.equal(a, b) for a, b in zip(first, again, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(first, other, strict=True))


def test_epoch_order_keeps_windows_of_one_sequence_together():
    ids = np.repeat([0, 1, 2], [7, 5, 9])
    order = epoch_order(ids, window=4, rng=np.random.default_rng(0))
    assert sorted(order) == list(range(len(ids)))
    pairs = (order[1:] == order[:-1] + 1) & (ids[order[1:]] == ids[order[:-1]])
    # Of the 6 + 4 + 8 consecutive pairs, a sequence of L frames loses at most (L + 2) // 4.
    assert pairs.sum() >= 18 - (2 + 1 + 2)
    assert not np.array_equal(order, np.arange(len(ids)))


def test_smoothness_penalty_forms():
    f = torch.tensor([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [9.0, 9.0]])
    ok = torch.tensor([True, True, False])  # rows 2 → 3 are different sequences
    assert smoothness_penalty(f, ok, "velocity").item() == pytest.approx((1 + 4) / 2)
    assert smoothness_penalty(f, ok, "acceleration").item() == pytest.approx(1.0)
    assert smoothness_penalty(f, torch.zeros(3, dtype=torch.bool), "velocity").item() == 0.0
    with pytest.raises(ValueError, match="smoothness_form"):
        PerceptionTrainConfig(smoothness_form="jerk")


def test_readout_recovers_a_linear_map_and_rejects_bad_shapes():
    rng = np.random.default_rng(0)
    features = rng.uniform(-1, 1, (40, 16))
    positions = features @ rng.normal(0, 0.1, (16, 2)) + [0.3, -0.2]
    errors = readout_error_cm(features[:30], positions[:30], features[30:], positions[30:],
                              ridge=0.0)
    assert errors.shape == (10,) and errors.max() < 1e-6
    with pytest.raises(ValueError, match="positions must be"):
        fit_readout(features, positions[:, :1])
    with pytest.raises(ValueError, match="differ in length"):
        fit_readout(features, positions[:10])


def test_briefly_trained_model_tracks_the_object_better_than_untrained(scene):
    config = PerceptionTrainConfig(epochs=6, seed=0)
    model, history = train_spatial_autoencoder(scene["inputs"], scene["targets"], scene["ids"],
                                               config, progress=False)
    assert history["recon_loss"][-1] < 0.2 * history["recon_loss"][0]

    def median_error_cm(m: SpatialAutoencoder) -> float:
        (fit_x, fit_pos), (eval_x, eval_pos) = scene["fit"], scene["eval"]
        return float(np.median(readout_error_cm(encode_images(m, fit_x), fit_pos,
                                                encode_images(m, eval_x), eval_pos)))

    torch.manual_seed(0)
    untrained = SpatialAutoencoder(config.model).train()
    with torch.no_grad():  # give the untrained model batch-norm statistics of this data
        for i in range(0, len(scene["inputs"]), 32):
            untrained(scene["inputs"][i:i + 32])
    trained_cm, untrained_cm = median_error_cm(model), median_error_cm(untrained)
    # Distractors are in the evaluation images only, the read-out is fit on clean ones.
    assert trained_cm < 2.0, (trained_cm, untrained_cm)
    assert trained_cm < 0.25 * untrained_cm, (trained_cm, untrained_cm)
    # the missed-object check (even images fit, odd ones score) tells the two apart as well
    eval_x, eval_pos = scene["eval"]
    checks = [missed_object_cm(m, eval_x, eval_pos, np.arange(len(eval_x)))
              for m in (model, untrained)]
    assert checks[0] < 0.25 * checks[1], checks

    (eval_x, _), extent = scene["eval"], model.config.pixel_extent
    fig = feature_points_figure(list(eval_x[:2]), list(encode_images(model, eval_x[:2])), extent)
    drawn = fig.axes[0].collections[0].get_offsets()
    np.testing.assert_allclose(drawn, feature_pixels(encode_images(model, eval_x[:1])[0],
                                                     extent), rtol=1e-6)


def _restart_case(monkeypatch, checks, **config):
    """A small training run whose missed-object check returns ``checks`` in turn."""
    calls = iter(checks)
    monkeypatch.setattr(train_module, "CHECK_IMAGES", 8)
    monkeypatch.setattr(train_module, "missed_object_cm", lambda *args: next(calls))
    gen = torch.Generator().manual_seed(0)
    inputs, targets = torch.randn(16, 3, 48, 48, generator=gen), torch.rand(16, 12, 12)
    ids, positions = np.arange(16) // 4, np.zeros((16, 2))
    base = dict(model=SMALL, epochs=2, batch_size=8, seed=3)
    restarted, history = train_spatial_autoencoder(
        inputs, targets, ids, PerceptionTrainConfig(**base, **config), progress=False,
        positions=positions)
    return restarted, history, (inputs, targets, ids, base)


def _same_weights(a: SpatialAutoencoder, b: SpatialAutoencoder) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(),
                                                 b.state_dict().values(), strict=True))


def test_a_draw_that_missed_the_object_restarts_from_the_next_seed(monkeypatch):
    model, history, (inputs, targets, ids, base) = _restart_case(monkeypatch, [30.0, 25.0, 1.0])
    assert history["restarts"] == 2 and history["missed_object_cm"] == [30.0, 25.0, 1.0]
    assert len(history["recon_loss"]) == 2  # the kept draw's epochs only
    direct, _ = train_spatial_autoencoder(inputs, targets, ids,
                                          PerceptionTrainConfig(**{**base, "seed": 2003}),
                                          progress=False)
    assert _same_weights(model, direct)  # exactly the draw of seed 3 + 2·1000


def test_a_draw_that_found_the_object_trains_as_without_the_check(monkeypatch):
    model, history, (inputs, targets, ids, base) = _restart_case(monkeypatch, [2.0])
    assert history["restarts"] == 0 and history["missed_object_cm"] == [2.0]
    plain, plain_history = train_spatial_autoencoder(inputs, targets, ids,
                                                     PerceptionTrainConfig(**base),
                                                     progress=False)
    assert _same_weights(model, plain) and plain_history["missed_object_cm"] == []


def test_restarts_are_bounded_and_can_be_switched_off(monkeypatch):
    _, history, _ = _restart_case(monkeypatch, [30.0, 30.0], max_restarts=1)
    assert history["restarts"] == 1 and history["missed_object_cm"] == [30.0, 30.0]
    _, history, _ = _restart_case(monkeypatch, [], restart_above_cm=None)
    assert history["restarts"] == 0 and history["missed_object_cm"] == []
    with pytest.raises(ValueError, match="restart_above_cm"):
        PerceptionTrainConfig(restart_above_cm=-1.0)


def test_measure_train_ratio_reports_both_loops():
    result = measure_train_ratio(SMALL, batch_size=8, n_batches=3, repeats=1)
    assert result["perception_train_ratio"] > 0
    assert result["train_images_per_second"] > 0 and result["bare_images_per_second"] > 0
