"""The camera pipeline (paper Sec. IV-A): shapes, content, geometry, robot-world noise."""

import mujoco
import numpy as np
import pytest
import torch

from dppt.sim.camera import (
    CAMERA,
    FRAME_FOVY,
    FRAME_H,
    FRAME_W,
    HEIGHT,
    OUT,
    WIDTH,
    crop_fovy,
    crop_resize,
    pipeline,
)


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
    col = (cols.mean() + 0.5) * OUT / WIDTH - 0.5
    row = (rows.mean() + 0.5) * OUT / HEIGHT - 0.5
    assert np.hypot(col - obs.object_pixel[0], row - obs.object_pixel[1]) < 2.0
    # and the object's pixels there are yellow in the network input
    c, r = np.round(obs.object_pixel).astype(int)
    raw = crop_resize(task._camera.render(task._data))
    red, green, blue = raw[r, c]
    assert red > 0.6 and green > 0.5 and blue < 0.3


def test_crop_resize_is_bilinear_of_the_render():
    rgb = np.random.default_rng(0).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    ref = torch.nn.functional.interpolate(torch.tensor(rgb).permute(2, 0, 1)[None].double(),
                                          size=(200, 200), mode="bilinear", align_corners=False)
    ref = ref[0].permute(1, 2, 0).numpy() / 255
    np.testing.assert_allclose(crop_resize(rgb), ref, atol=1.01 / 255)  # uint8 rounding


def _cropped_frame_pipeline(task, noise_std, seed):
    """The pipeline before the lean camera: render the 50° 640x480 frame, crop its central
    550x350, resize, noise, centre (numpy, as that pipeline did)."""
    model = task.model
    cam = model.camera(CAMERA).id
    fovy = float(model.cam_fovy[cam])
    model.cam_fovy[cam] = FRAME_FOVY
    with mujoco.Renderer(model, FRAME_H, FRAME_W) as r:
        r.update_scene(task._data, camera=CAMERA)
        frame = r.render()
    model.cam_fovy[cam] = fovy
    y0, x0 = (FRAME_H - HEIGHT) // 2, (FRAME_W - WIDTH) // 2
    crop = torch.from_numpy(frame[y0:y0 + HEIGHT, x0:x0 + WIDTH].copy())
    small = torch.nn.functional.interpolate(crop.permute(2, 0, 1)[None], size=(OUT, OUT),
                                            mode="bilinear", align_corners=False)[0]
    img = small.permute(1, 2, 0).numpy().astype(np.float32) / np.float32(255)
    noise = torch.randn(img.shape, generator=torch.Generator().manual_seed(seed)).numpy()
    img = np.clip(img + np.float32(noise_std) * noise, 0.0, 1.0)
    return img - img.reshape(-1, 3).mean(0)


def test_camera_fov_is_the_crop_of_the_paper_frame(tasks):
    task = tasks("grasp", "robot")
    fovy = task.model.cam_fovy[task.model.camera(CAMERA).id]
    assert abs(fovy - crop_fovy()) < 1e-6
    assert abs(crop_fovy(FRAME_FOVY, FRAME_H, FRAME_H) - FRAME_FOVY) < 1e-9


@pytest.mark.parametrize("world, condition", [("sim", "none"), ("robot", "known"),
                                              ("robot", "unknown")])
def test_lean_camera_matches_the_crop_after_render_pipeline(tasks, world, condition):
    """The documented tolerance (docs/design.md §3): every value within 1/255 + 1e-6 of the
    crop-after-render pipeline and a mean absolute difference below 2e-4 (0.05 uint8 levels:
    a few pixels differ by one level, which also moves the image mean a little)."""
    task = tasks("grasp", world)
    noise = task.world.p.image_noise_std if task.world.p else 0.0
    for seed in range(3):
        scene = task.make_scene(seed, condition)
        new = task.observe(scene, seed=77 + seed).image
        old = _cropped_frame_pipeline(task, noise, 77 + seed)
        diff = np.abs(new - old)
        assert diff.max() <= 1 / 255 + 1e-6
        assert diff.mean() < 2e-4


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
    with pytest.raises(ValueError, match="rgb must be 350x550x3"):
        pipeline(np.zeros((200, 200, 3), np.uint8))
