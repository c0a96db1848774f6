"""The camera pipeline (paper Sec. IV-A): shapes, content, geometry, robot-world noise."""

import numpy as np
import pytest
import torch

from dppt.sim.camera import CROP_H, CROP_W, CROP_X0, CROP_Y0, OUT, crop_resize, pipeline


def test_observation_shape_and_content(tasks):
    task = tasks("grasp", "sim")
    obs = task.observe(task.make_scene(0, "known"))
    assert obs.image.shape == (200, 200, 3) and obs.image.dtype == np.float32
    assert obs.image.std() > 0.05  # not constant
    np.testing.assert_allclose(obs.image.reshape(-1, 3).mean(0), 0.0, atol=1e-5)  # centred


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_object_appears_where_its_position_projects(tasks, seed):
    task = tasks("grasp", "sim")
    scene = task.make_scene(seed)
    obs = task.observe(scene)
    seg = task._camera.segmentation(task._data)
    geoms = [task.model.geom(n).id for n in ("object_body", "object_head")]
    rows, cols = np.nonzero(np.isin(seg, geoms))
    assert len(rows) > 20
    # centroid in the 200x200 image (same crop and scaling as the pipeline)
    col = (cols.mean() + 0.5 - CROP_X0) * OUT / CROP_W - 0.5
    row = (rows.mean() + 0.5 - CROP_Y0) * OUT / CROP_H - 0.5
    assert np.hypot(col - obs.object_pixel[0], row - obs.object_pixel[1]) < 2.0
    # and the object's pixels there are yellow in the network input
    c, r = np.round(obs.object_pixel).astype(int)
    raw = crop_resize(task._camera.render(task._data))
    red, green, blue = raw[r, c]
    assert red > 0.6 and green > 0.5 and blue < 0.3


def test_crop_resize_is_bilinear_of_the_central_crop():
    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    ref = torch.nn.functional.interpolate(
        torch.tensor(rgb[CROP_Y0:CROP_Y0 + CROP_H, CROP_X0:CROP_X0 + CROP_W]).permute(2, 0, 1)[
            None].double(), size=(200, 200), mode="bilinear", align_corners=False)
    ref = ref[0].permute(1, 2, 0).numpy() / 255
    np.testing.assert_allclose(crop_resize(rgb), ref, atol=1.01 / 255)  # uint8 rounding


def test_robot_camera_differs_and_noise_is_seeded(tasks):
    sim, robot = tasks("grasp", "sim"), tasks("grasp", "robot")
    scene = sim.make_scene(4)
    a, b = robot.observe(scene), robot.observe(scene)
    np.testing.assert_array_equal(a.image, b.image)
    assert not np.array_equal(a.image, robot.observe(scene, seed=99).image)
    clean = sim.observe(scene)
    assert np.abs(clean.image - a.image).mean() > 0.005
    assert np.linalg.norm(clean.object_pixel - a.object_pixel) > 0.5  # camera pose error


def test_pipeline_rejects_wrong_size():
    with pytest.raises(ValueError, match="rgb must be 480x640x3"):
        pipeline(np.zeros((200, 200, 3), np.uint8))
