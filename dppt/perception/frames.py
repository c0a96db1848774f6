"""What the perception training set renders: one variant's frames, the image pieces made from
them and the robust variant's procedural pool (paper Sec. III-A; docs/design.md §6).

:class:`VariantRenderer` (one per process, closed) renders a variant's clean and distractor frames
for both task regions (``REGION_TASKS``); :func:`resized_uint8` and :func:`finish_input` turn a
frame into the camera's input, :func:`target_image` into the 60×60 luma target.
:mod:`dppt.perception.dataset` samples the variants and caches the set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch
import torch.nn.functional as F

from dppt.perception.objects import (
    excluded_colours,
    procedural_model,
    procedural_objects,
    robust_colours,
)
from dppt.seeding import ROBUST_POOL_STREAM
from dppt.sim.camera import finish, project, resize_uint8
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import Scene, Task

#: ``config`` below is a :class:`dppt.perception.dataset.DatasetConfig` (not imported: the dataset
#: module imports this one)
DatasetConfig = Any

REGION_TASKS = ("grasp", "throw")  #: the tasks whose object regions the perception model covers
TARGET_SIZE = 60
LUMA = (0.299, 0.587, 0.114)  #: ITU-R 601 grayscale weights
OBJECT_CENTRE_HEIGHT = 0.045  #: the object's centre above its base (as Task.observe)


# ------------------------------------------------------------------------------ image pieces
def finish_input(small: np.ndarray, noise_std: float, seed: int) -> np.ndarray:
    """A resized uint8 200×200×3 frame → the network input, exactly as ``camera.pipeline`` does.

    The same function (:func:`dppt.sim.camera.finish`: seeded noise, clipping, per-image
    mean-centring), so a stored uint8 image plus its seed is the camera's observation.
    """
    return finish(small, noise_std, seed)


def resized_uint8(rgb: np.ndarray) -> np.ndarray:
    """350×550 render → the camera's 200×200 resize, as exact uint8."""
    return resize_uint8(rgb)


def target_image(rgb: np.ndarray, size: int = TARGET_SIZE) -> np.ndarray:
    """350×550 clean render → ``size``×``size`` float32 grayscale in [0, 1] (the target).

    The same field of view as the input; area averaging (the object spans ~3 target pixels,
    plain bilinear sampling would alias it away at some positions), then ITU-R 601 luma.
    """
    frame = torch.from_numpy(rgb)
    small = F.interpolate(frame.permute(2, 0, 1)[None].float(), size=(size, size),
                          mode="area")[0] / 255.0
    gray = (small * torch.tensor(LUMA).view(3, 1, 1)).sum(0)
    return gray.clamp(0.0, 1.0).numpy().astype(np.float32)


def composite(clean: np.ndarray, distractor_frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Distractor pixels (``mask``) from ``distractor_frame``, every other pixel from ``clean``."""
    return np.where(mask[..., None], distractor_frame, clean)


# ------------------------------------------------------------------------------ robust pool
def robust_pool(config: DatasetConfig) -> list[dict[str, Any]]:
    """The robust variant's procedural distractors (``robust_<i>``, :mod:`dppt.perception.objects`)
    from the dataset seed on the pool's own stream."""
    return procedural_objects(config.n_procedural, config.seed,
                              robust_colours(config.n_procedural, config.decoy_fraction,
                                             excluded_colours(), config.decoy_bins),
                              stream=ROBUST_POOL_STREAM)


def robust_model(config: DatasetConfig) -> mujoco.MjModel:
    """The ``robot`` world with the robust pool's mocap bodies added (via MjSpec)."""
    return procedural_model(robust_pool(config))


# -------------------------------------------------------------------------------- renderer
@dataclass
class Frames:
    """The renders of one variant: clean, with distractors, and (if asked) the distractor mask."""

    clean: np.ndarray  #: 350×550×3 uint8 render, object only
    distractor_frame: np.ndarray  #: 350×550×3 uint8, object and distractors
    mask: np.ndarray | None = None  #: 350×550 bool, pixels whose geom is a distractor's

    @property
    def composite(self) -> np.ndarray:
        """The paper's overlay ``where(mask, distractor frame, clean)``: without shadows it *is*
        the distractor frame, pixel for pixel (asserted in tests/test_perception_data.py), so
        the dataset renders no segmentation (docs/design.md §6)."""
        return self.distractor_frame


class VariantRenderer:
    """Renders the frames of dataset variants for both task regions; one per process, closed.

    ``variant='robust'`` swaps each task's model for :func:`robust_model` (the original bodies,
    geoms and joints keep their ids: the procedural bodies are appended), so the task's
    placement code positions the ``robust_<i>`` bodies like any other distractor.
    """

    def __init__(self, config: DatasetConfig) -> None:
        self.config = config
        self.tasks: dict[str, Task] = {}
        for name in REGION_TASKS:
            task = make_task(name, "robot")
            if config.variant == "robust":
                task.use_model(robust_model(config))
            self.tasks[name] = task
        model = self.tasks[REGION_TASKS[0]].model
        self.known = [f"known_{i}" for i in range(4)]
        self.procedural = [f"robust_{i}" for i in range(config.n_procedural)
                           if config.variant == "robust"]
        prefixes = ("known_", "unknown_", "robust_")
        self.distractor_geoms = np.array([g for g in range(model.ngeom) if model.body(
            model.geom_bodyid[g]).name.startswith(prefixes)])
        p = self.tasks[REGION_TASKS[0]].world.p
        self.noise_std = float(p.image_noise_std) if p is not None else 0.0

    def frames(self, task: str, object_pos: np.ndarray,
               distractors: tuple[tuple[str, tuple[float, float]], ...],
               mask: bool = False) -> Frames:
        """The clean and distractor renders; ``mask``: also the distractors' segmentation."""
        t = self.tasks[task]
        clean = t.render(Scene(0, np.asarray(object_pos, float)))
        if not distractors:
            return Frames(clean, clean, np.zeros(clean.shape[:2], bool) if mask else None)
        scene = Scene(0, np.asarray(object_pos, float), distractors, "known")
        frame = t.render(scene)
        seg = (np.isin(t.render(scene, segmentation=True), self.distractor_geoms) if mask
               else None)
        return Frames(clean, frame, seg)

    def pixel_jacobian(self, task: str, object_pos: np.ndarray) -> np.ndarray:
        """d(column, row) / d(x, y) of the object's centre in the 200×200 image, 2×2."""
        t = self.tasks[task]
        t.place(t._data, Scene(0, np.asarray(object_pos, float)))
        centre = np.asarray(object_pos, float) + [0.0, 0.0, OBJECT_CENTRE_HEIGHT]
        eps = 1e-3
        cols = [(project(t.model, t._data, centre + d) - project(t.model, t._data, centre - d))
                / (2 * eps) for d in (np.array([eps, 0, 0]), np.array([0, eps, 0]))]
        return np.stack(cols, axis=1)

    def object_pixel(self, task: str, object_pos: np.ndarray) -> np.ndarray:
        t = self.tasks[task]
        t.place(t._data, Scene(0, np.asarray(object_pos, float)))
        return project(t.model, t._data,
                       np.asarray(object_pos, float) + [0.0, 0.0, OBJECT_CENTRE_HEIGHT])

    def close(self) -> None:
        for task in self.tasks.values():
            task.close()

    def __enter__(self) -> VariantRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
