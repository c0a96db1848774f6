"""The overhead camera and the paper's image pipeline (paper Sec. IV-A, docs/design.md §3).

Render 640x480 RGB from the ``overhead`` camera, crop the central 550x350 pixels, resize to
200x200 (bilinear, precomputed gather indices: no per-frame allocation of weights), and
mean-centre. *Mean-centred* is per image and per channel on [0, 1] intensities: it removes the
global brightness change of the ``robot`` world's lighting, which a fixed dataset mean would not.

Renderers are created lazily inside the process that uses them (EGL contexts are not fork-safe)
and should be closed (``Camera.close`` or use it as a context manager); one still open at
interpreter exit is closed by :mod:`dppt.sim.lifecycle` before MuJoCo's EGL module is torn down.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
import torch.nn.functional as F

from dppt.sim import lifecycle
from dppt.threads import torch_threads

WIDTH, HEIGHT = 640, 480  #: raw render
CROP_W, CROP_H = 550, 350  #: central crop
OUT = 200  #: output side (200x200)
CROP_X0 = (WIDTH - CROP_W) // 2
CROP_Y0 = (HEIGHT - CROP_H) // 2
CAMERA = "overhead"


def crop_resize(rgb: np.ndarray) -> np.ndarray:
    """640x480x3 uint8 -> 200x200x3 float32 in [0, 1]: central 550x350 crop, bilinear resize.

    Bilinear with pixel-centre alignment (``align_corners=False``), computed by torch on uint8
    (0.3 ms, vs about 2 ms for the same in numpy); its fixed-point uint8 result is within 1/255.
    """
    if rgb.shape != (HEIGHT, WIDTH, 3):
        raise ValueError(f"rgb must be {HEIGHT}x{WIDTH}x3, got {rgb.shape}")
    crop = torch.from_numpy(rgb[CROP_Y0:CROP_Y0 + CROP_H, CROP_X0:CROP_X0 + CROP_W])
    # one thread: torch's idle OpenMP workers would otherwise spin on the cores that the
    # (multi-threaded, software) renderer needs for the next frame
    with torch_threads(1):
        small = F.interpolate(crop.permute(2, 0, 1)[None], size=(OUT, OUT), mode="bilinear",
                              align_corners=False)[0].permute(1, 2, 0)
    return small.numpy().astype(np.float32) * np.float32(1.0 / 255.0)


_ONES = np.ones(OUT * OUT, dtype=np.float32)


def mean_centre(img: np.ndarray) -> np.ndarray:
    """Subtract each channel's mean (per image): the paper's mean-centred input."""
    flat = img.reshape(-1, img.shape[-1])
    mean = (_ONES @ flat if len(flat) == len(_ONES) else flat.sum(0)) / np.float32(len(flat))
    return img - mean.astype(np.float32)


def pipeline(rgb: np.ndarray, noise_std: float = 0.0, seed: int | None = None) -> np.ndarray:
    """The full observation pipeline: raw 640x480 render -> 200x200x3 mean-centred float32.

    ``noise_std`` adds Gaussian pixel noise (seeded by ``seed``) before centring: the robot
    world's camera noise.
    """
    img = crop_resize(rgb)
    if noise_std > 0:
        gen = torch.Generator().manual_seed(0 if seed is None else int(seed))
        noise = torch.randn(img.shape, generator=gen).numpy()  # single-threaded op
        img = np.clip(img + np.float32(noise_std) * noise, 0.0, 1.0)
    return mean_centre(img)


class Camera:
    """Renders the overhead camera of a model; one per process, closed after use."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._renderer: mujoco.Renderer | None = None
        self._seg: mujoco.Renderer | None = None

    def _get(self, segmentation: bool) -> mujoco.Renderer:
        if segmentation:
            if self._seg is None:
                self._seg = mujoco.Renderer(self.model, HEIGHT, WIDTH)
                self._seg.enable_segmentation_rendering()
                lifecycle.track(self)
            return self._seg
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, HEIGHT, WIDTH)
            lifecycle.track(self)
        return self._renderer

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """Raw 480x640x3 uint8 RGB frame."""
        r = self._get(False)
        r.update_scene(data, camera=CAMERA)
        return r.render()

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Raw 480x640 array of geom ids (-1 for background)."""
        r = self._get(True)
        r.update_scene(data, camera=CAMERA)
        seg = r.render()
        return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)

    def close(self) -> None:
        """Free the renderers' EGL contexts (idempotent; a later render makes new ones)."""
        for r in (self._renderer, self._seg):
            if r is not None:
                r.close()
        self._renderer = self._seg = None
        lifecycle.untrack(self)

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def project(model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
    """World points ``[..., 3]`` -> (column, row) pixel coordinates in the 200x200 image.

    Pinhole model of MuJoCo's camera (looks along its -z axis, y up), then the crop and resize.
    """
    cam = model.camera(CAMERA).id
    pos, rot = data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3)
    p = (np.asarray(points, dtype=np.float64) - pos) @ rot  # camera frame coordinates
    f = 0.5 * HEIGHT / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    u = WIDTH / 2 + f * p[..., 0] / -p[..., 2]
    v = HEIGHT / 2 - f * p[..., 1] / -p[..., 2]
    col = (u - CROP_X0) * OUT / CROP_W - 0.5
    row = (v - CROP_Y0) * OUT / CROP_H - 0.5
    return np.stack([col, row], axis=-1)
