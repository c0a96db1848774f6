"""The overhead camera and the paper's image pipeline (paper Sec. IV-A; docs/design.md §3,
*Camera and image pipeline*).

The paper's camera gives 640x480 frames (``FRAME_W``, ``FRAME_H``, vertical field of view
``FRAME_FOVY`` = 50°) of which the central 550x350 pixels are cropped and resized to 200x200.
:class:`Camera` renders that crop directly: the ``overhead`` camera's vertical field of view is
the crop's (:func:`crop_fovy`, 37.56°) and it renders ``[350, 550, 3]`` uint8 RGB, with the focal
length and pixel centres of the frame's central crop. :func:`pipeline` then gives the
observation ``[200, 200, 3]`` float32: bilinear resize (pixel-centre aligned), the ``robot``
world's seeded Gaussian pixel noise (``noise_std`` on [0, 1] intensities), clipping to [0, 1],
per-image per-channel mean-centring. :func:`project` maps world points (m) to pixel
(column, row) of the 200x200 image, for ground truth only.

Renderers are created lazily in the process that uses them (EGL contexts are not fork-safe);
close them (``Camera.close`` or a ``with`` block); :mod:`dppt.sim.lifecycle` closes any left
open at interpreter exit.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch
import torch.nn.functional as F

from dppt.sim import lifecycle
from dppt.threads import torch_threads

FRAME_W, FRAME_H = 640, 480  #: the paper's camera frame
FRAME_FOVY = 50.0  #: its vertical field of view (degrees)
WIDTH, HEIGHT = 550, 350  #: what is rendered: the frame's central 550x350 crop
OUT = 200  #: output side (200x200)
CAMERA = "overhead"
PARKED_BELOW_Z = -0.5  #: geoms below this height (m) are parked out of sight, not drawn
HIDDEN_GROUP = 5  #: a geom group MuJoCo's default visual options do not draw


def crop_fovy(fovy: float = FRAME_FOVY, frame_h: int = FRAME_H, crop_h: int = HEIGHT) -> float:
    """Vertical field of view (degrees) of the central ``crop_h`` rows of a ``frame_h`` frame.

    Same focal length in pixels: ``tan(crop/2) = crop_h / frame_h · tan(fovy/2)``; the overhead
    camera of ``pr2_scene.xml`` carries this value.
    """
    return math.degrees(2 * math.atan(crop_h / frame_h * math.tan(math.radians(fovy) / 2)))


def _check(rgb: np.ndarray) -> None:
    if rgb.shape != (HEIGHT, WIDTH, 3):
        raise ValueError(f"rgb must be {HEIGHT}x{WIDTH}x3, got {rgb.shape}")


def _resize(rgb: np.ndarray) -> torch.Tensor:
    # bilinear on uint8 (fixed point, within 1/255 of float), 0.3 ms; one thread: torch's idle
    # OpenMP workers would otherwise spin on the cores the (software) renderer needs next
    with torch_threads(1):
        return F.interpolate(torch.from_numpy(rgb).permute(2, 0, 1)[None], size=(OUT, OUT),
                             mode="bilinear", align_corners=False)[0].permute(1, 2, 0)


def resize_uint8(rgb: np.ndarray) -> np.ndarray:
    """350x550x3 uint8 render -> 200x200x3 uint8, bilinear with pixel-centre alignment."""
    _check(rgb)
    return _resize(rgb).numpy()


def crop_resize(rgb: np.ndarray) -> np.ndarray:
    """350x550x3 uint8 render -> 200x200x3 float32 in [0, 1] (the image before noise, centring).

    The name keeps the paper's wording: the render *is* the 550x350 crop of the 640x480 frame.
    """
    return resize_uint8(rgb).astype(np.float32) * np.float32(1.0 / 255.0)


def finish(small: np.ndarray | torch.Tensor, noise_std: float = 0.0,
           seed: int | None = None) -> np.ndarray:
    """200x200x3 uint8 resized image -> the network input: noise, clip, mean-centre (float32).

    Noise is ``noise_std`` × a standard normal from a torch generator seeded by ``seed``, added
    to intensities in [0, 1] and clipped; then each channel's mean over the image is subtracted.
    """
    with torch_threads(1):  # every op: a 2-thread op wakes OpenMP workers that then spin
        img = torch.as_tensor(small).to(torch.float32).mul_(1.0 / 255.0)
        if noise_std > 0:
            gen = torch.Generator().manual_seed(0 if seed is None else int(seed))
            img.add_(torch.randn(img.shape, generator=gen), alpha=float(noise_std))
            img.clamp_(0.0, 1.0)
        img -= img.mean(dim=(0, 1))
    return img.numpy()


def pipeline(rgb: np.ndarray, noise_std: float = 0.0, seed: int | None = None) -> np.ndarray:
    """The full observation pipeline: 350x550 render -> 200x200x3 mean-centred float32.

    ``noise_std`` adds Gaussian pixel noise (seeded by ``seed``) before centring: the robot
    world's camera noise.
    """
    _check(rgb)
    return finish(_resize(rgb), noise_std, seed)


class Camera:
    """Renders the overhead camera of a model; one per process, closed after use."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._renderer: mujoco.Renderer | None = None
        self._seg: mujoco.Renderer | None = None
        self._groups = model.geom_group.copy()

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

    def _update(self, r: mujoco.Renderer, data: mujoco.MjData) -> None:
        """The scene to draw, without the geoms parked below the floor.

        Unused distractors wait at z = -1 m (``Task.place``), where the opaque floor hides them;
        geoms below ``PARKED_BELOW_Z`` are moved to ``HIDDEN_GROUP`` (which MuJoCo does not draw by
        default) for the update, which changes no pixel and saves their drawing cost.
        """
        parked = data.geom_xpos[:, 2] < PARKED_BELOW_Z
        self.model.geom_group[:] = np.where(parked, HIDDEN_GROUP, self._groups)
        try:
            r.update_scene(data, camera=CAMERA)
        finally:
            self.model.geom_group[:] = self._groups

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The 350x550x3 uint8 RGB render (the frame's central crop)."""
        r = self._get(False)
        self._update(r, data)
        return r.render()

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """The 350x550 array of geom ids (-1 for background)."""
        r = self._get(True)
        self._update(r, data)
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

    Pinhole model of MuJoCo's camera (looks along its -z axis, y up), then the resize.
    """
    cam = model.camera(CAMERA).id
    pos, rot = data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3)
    p = (np.asarray(points, dtype=np.float64) - pos) @ rot  # camera frame coordinates
    f = 0.5 * HEIGHT / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    u = WIDTH / 2 + f * p[..., 0] / -p[..., 2]
    v = HEIGHT / 2 - f * p[..., 1] / -p[..., 2]
    col = u * OUT / WIDTH - 0.5
    row = v * OUT / HEIGHT - 0.5
    return np.stack([col, row], axis=-1)
