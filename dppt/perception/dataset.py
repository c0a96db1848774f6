"""The perception training set: base renders expanded by displacement and distractors (paper
Sec. III-A; docs/design.md §6, *Training set*).

:func:`build_dataset` ``(DatasetConfig)`` renders (or loads from the cache) a
:class:`PerceptionDataset` of ``n_base × n_variants`` images (paper: 50 × 108 = 5400):
``n_base`` object positions seen by the ``robot`` camera (a Latin hypercube per base group,
``BASE_GROUPS``), each variant a re-render with the object moved along a random walk in image
pixels and 1-4 distractors placed by the rule of ``Task.make_scene``: ``known`` bodies, or for
``robust`` also the procedural objects of :func:`robust_pool` (:mod:`dppt.perception.objects`).
Inputs: the uint8 200×200 resized frame plus its noise seed (:meth:`PerceptionDataset.inputs`
applies the camera's noise and centring); targets: the clean frame, area-averaged to 60×60 luma
in [0, 1]; ``sequence_ids``: one sequence per base image (the smoothness penalty's). The cache
key hashes the config, ``GENERATOR_VERSION``, the code, the scene file and the ``robot`` world.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from dppt.fingerprint import code_fingerprint
from dppt.io import (
    CORRUPT_FILE_ERRORS,
    cache_dir,
    config_hash,
    discard_corrupt,
    verify_digest,
    write_artefact,
)
from dppt.perception.frames import (
    REGION_TASKS,
    TARGET_SIZE,
    Frames,
    VariantRenderer,
    composite,
    finish_input,
    resized_uint8,
    robust_model,
    robust_pool,
    target_image,
)
from dppt.perception.objects import (
    COLOUR_BINS,
)
from dppt.seeding import (
    DATASET_BASES_STREAM,
    DATASET_DISTRACTOR_STREAM,
    DATASET_NOISE_STREAM,
    DATASET_WALK_STREAM,
)
from dppt.sim.tasks import TASKS
from dppt.sim.tasks.base import TABLE_Z
from dppt.sim.worlds import WorldConfig, scene_xml_path

VARIANTS = ("paper", "robust")
BOTH = "both"  #: posture of a base group whose variants alternate between the two arm postures
#: (object region, arm posture) of the base images: the grasp region with the arm tucked away (the
#: raised throwing arm would hide it); the throw region alternately with the raised arm (as the
#: throw task sees it) and the tucked arm
BASE_GROUPS = (("grasp", "grasp"), ("throw", BOTH))
DISTRACTOR_AREA = (0.3, 1.6, -0.4, 0.7)  #: as Task.make_scene: where distractors may stand
MIN_OBJECT_GAP, MIN_DISTRACTOR_GAP = 0.12, 0.10  #: m, as Task.make_scene
GENERATOR_VERSION = 2  #: bump when a code change alters the generated images


@dataclass(frozen=True)
class DatasetConfig:
    """What the perception training set is made of (docs/design.md §6); defaults = paper size.

    ``n_base`` base positions (split between the ``base_groups``) × ``n_variants`` variants each =
    ``n_base * n_variants`` images (50 × 108 = 5400 in the paper).
    """

    variant: str = "paper"
    n_base: int = 50
    n_variants: int = 108
    max_shift_px: float = 3.0
    shift_step_px: float = 0.5  #: consecutive variants: the object moves this much (std, px)
    min_distractors: int = 1
    max_distractors: int = 4
    n_procedural: int = 64  #: robust only: size of the procedural distractor pool
    known_fraction: float = 0.5  #: robust only: probability that a slot holds a known distractor
    #: robust only: share of the procedural pool coloured by ``decoy_bins`` (decoys: the
    #: object's yellow, neighbouring hues, the table's colour; 0: every colour kept away from
    #: the object's). Chosen on the held-out benchmark (docs/design.md §6)
    decoy_fraction: float = 0.5
    decoy_bins: tuple[str, ...] = ("object_hue", "near_hue", "table")  #: robust: decoy colours
    base_groups: tuple[tuple[str, str], ...] = BASE_GROUPS
    seed: int = 0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        groups = tuple(tuple(g) for g in self.base_groups)
        object.__setattr__(self, "base_groups", groups)
        if not groups or any(len(g) != 2 or g[0] not in REGION_TASKS
                             or g[1] not in (*REGION_TASKS, BOTH) for g in groups):
            raise ValueError(f"base_groups must be non-empty (region, posture) pairs, region in "
                             f"{REGION_TASKS}, posture in {(*REGION_TASKS, BOTH)}; "
                             f"got {self.base_groups}")
        if self.n_base < len(groups):
            raise ValueError(f"n_base must be >= {len(groups)} (one per base group), "
                             f"got {self.n_base}")
        if self.n_variants < 1:
            raise ValueError(f"n_variants must be >= 1, got {self.n_variants}")
        if self.max_shift_px < 0 or self.shift_step_px < 0:
            raise ValueError(f"max_shift_px and shift_step_px must be >= 0, got "
                             f"{self.max_shift_px}, {self.shift_step_px}")
        if not 0 <= self.min_distractors <= self.max_distractors <= 4:
            raise ValueError("need 0 <= min_distractors <= max_distractors <= 4, got "
                             f"{self.min_distractors}, {self.max_distractors}")
        if self.n_procedural < self.max_distractors:
            raise ValueError(f"n_procedural must be >= max_distractors ({self.max_distractors}), "
                             f"got {self.n_procedural}")
        if not 0.0 <= self.known_fraction <= 1.0:
            raise ValueError(f"known_fraction must be in [0, 1], got {self.known_fraction}")
        if not 0.0 <= self.decoy_fraction <= 1.0:
            raise ValueError(f"decoy_fraction must be in [0, 1], got {self.decoy_fraction}")
        object.__setattr__(self, "decoy_bins", tuple(self.decoy_bins))
        if not self.decoy_bins or not set(self.decoy_bins) <= set(COLOUR_BINS):
            raise ValueError(f"decoy_bins must be a non-empty subset of {COLOUR_BINS}, "
                             f"got {self.decoy_bins}")

    @property
    def n_images(self) -> int:
        return self.n_base * self.n_variants

    def key(self) -> str:
        """Cache key: this config, the generator's code, the scene XML and the robot world."""
        scene = hashlib.sha256(Path(scene_xml_path()).read_bytes()).hexdigest()
        return config_hash(self, GENERATOR_VERSION, scene, WorldConfig("robot"),
                           code_fingerprint(["dppt.perception.dataset"]))


# ------------------------------------------------------------------------------ sampling
def base_positions(config: DatasetConfig) -> list[tuple[str, str, np.ndarray]]:
    """``(region, posture, object position)`` of each base image.

    ``n_base`` is split as evenly as possible over ``config.base_groups`` (earlier groups get
    the remainder); within a group the positions are a Latin hypercube of the region.
    """
    rng = np.random.default_rng([config.seed, DATASET_BASES_STREAM])
    out: list[tuple[str, str, np.ndarray]] = []
    n_groups = len(config.base_groups)
    counts = [config.n_base // n_groups + (g < config.n_base % n_groups)
              for g in range(n_groups)]
    for (region, posture), k in zip(config.base_groups, counts, strict=True):
        x0, x1, y0, y1 = TASKS[region].region
        fx = (rng.permutation(k) + rng.uniform(size=k)) / k
        fy = (rng.permutation(k) + rng.uniform(size=k)) / k
        for a, b in zip(fx, fy, strict=True):
            out.append((region, posture,
                        np.array([x0 + a * (x1 - x0), y0 + b * (y1 - y0), TABLE_Z])))
    return out


def sample_distractors(rng: np.random.Generator, object_xy: np.ndarray, names: list[str],
                       count: int) -> tuple[tuple[str, tuple[float, float]], ...]:
    """``count`` of ``names`` at random table positions, by ``Task.make_scene``'s rule."""
    x0, x1, y0, y1 = DISTRACTOR_AREA
    placed: list[tuple[str, tuple[float, float]]] = []
    for name in names[:count]:
        for _ in range(100):
            xy = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
            if np.hypot(*np.subtract(xy, object_xy)) > MIN_OBJECT_GAP and all(
                    np.hypot(*np.subtract(xy, p)) > MIN_DISTRACTOR_GAP for _, p in placed):
                placed.append((name, xy))
                break
    return tuple(placed)


def displacement_path(rng: np.random.Generator, n: int, max_px: float,
                      step_px: float) -> np.ndarray:
    """``n`` pixel offsets ``[n, 2]``: a random walk (Gaussian steps of ``step_px``) kept inside
    the disc of radius ``max_px``, starting at a uniform point of the disc."""
    radius, angle = max_px * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    point = radius * np.array([np.cos(angle), np.sin(angle)])
    path = np.empty((n, 2))
    for i in range(n):
        path[i] = point
        point = point + rng.normal(0.0, step_px, 2)
        norm = np.linalg.norm(point)
        if norm > max_px:  # reflect back into the disc
            point *= (2 * max_px - norm) / norm if norm < 2 * max_px else 0.0
    return path


def _variant_rngs(config: DatasetConfig, base: int, variant: int) -> list[np.random.Generator]:
    """Independent streams for distractors and noise: the robust variant shares the paper
    variant's displacements and noise seeds, only the distractors differ."""
    return [np.random.default_rng([config.seed, base, variant, stream])
            for stream in (DATASET_DISTRACTOR_STREAM, DATASET_NOISE_STREAM)]


def _choose_names(config: DatasetConfig, renderer: VariantRenderer,
                  rng: np.random.Generator, count: int) -> list[str]:
    if config.variant == "paper":
        return [str(n) for n in rng.permutation(renderer.known)[:count]]
    known = list(rng.permutation(renderer.known))
    procedural = list(rng.permutation(renderer.procedural))
    return [str(known.pop() if rng.uniform() < config.known_fraction else procedural.pop())
            for _ in range(count)]


# -------------------------------------------------------------------------------- dataset
@dataclass
class PerceptionDataset:
    """The training set: stored compactly; :meth:`inputs` gives the network's input tensor."""

    config: DatasetConfig
    images: np.ndarray  #: [N, 200, 200, 3] uint8, crop-resized composites (before noise)
    noise_seeds: np.ndarray  #: [N] int64, the camera-noise seed of each image
    targets: np.ndarray  #: [N, 60, 60] float32, clean grayscale in [0, 1]
    sequence_ids: np.ndarray  #: [N] base-image index (one sequence per base image)
    task_ids: np.ndarray  #: [N] object region: index into REGION_TASKS
    posture_ids: np.ndarray  #: [N] arm posture (whose task's home): index into REGION_TASKS
    object_pos: np.ndarray  #: [N, 3] displaced object position (m)
    object_pixel: np.ndarray  #: [N, 2] its (column, row) in the 200×200 image
    n_distractors: np.ndarray  #: [N]
    noise_std: float
    seconds: float  #: time it took to build (also when loaded from the cache)
    content_hash: str
    cached: bool = False
    load_seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.images)

    def inputs(self, progress: bool = False) -> torch.Tensor:
        """Float32 ``[N, 3, 200, 200]`` mean-centred inputs with the camera noise."""
        out = torch.empty((len(self), 3, *self.images.shape[1:3]), dtype=torch.float32)
        for i in tqdm(range(len(self)), desc="perception inputs", unit="img",
                      disable=not progress, leave=False):
            img = finish_input(self.images[i], self.noise_std, int(self.noise_seeds[i]))
            out[i] = torch.from_numpy(img).permute(2, 0, 1)
        return out

    def target_tensor(self) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(self.targets, dtype=np.float32))


_ARRAYS = ("images", "noise_seeds", "targets", "sequence_ids", "task_ids", "posture_ids",
           "object_pos", "object_pixel", "n_distractors")


def _content_hash(arrays: dict[str, np.ndarray]) -> str:
    return config_hash(*(arrays[k] for k in _ARRAYS))


def dataset_path(config: DatasetConfig) -> Path:
    return cache_dir() / "perception" / f"dataset-{config.variant}-{config.key()}.npz"


def render_dataset(config: DatasetConfig, progress: bool = True) -> PerceptionDataset:
    """Render the dataset (no cache); deterministic in ``config``."""
    start = time.perf_counter()
    n = config.n_images
    arrays = {"images": np.empty((n, 200, 200, 3), np.uint8),
              "noise_seeds": np.empty(n, np.int64),
              "targets": np.empty((n, TARGET_SIZE, TARGET_SIZE), np.float32),
              "sequence_ids": np.repeat(np.arange(config.n_base), config.n_variants),
              "task_ids": np.empty(n, np.int64), "posture_ids": np.empty(n, np.int64),
              "object_pos": np.empty((n, 3)), "object_pixel": np.empty((n, 2)),
              "n_distractors": np.empty(n, np.int64)}
    bar = tqdm(total=n, desc=f"perception dataset ({config.variant})", unit="img",
               disable=not progress)
    with VariantRenderer(config) as renderer:
        for b, (region, posture, base) in enumerate(base_positions(config)):
            inverse = np.linalg.inv(renderer.pixel_jacobian(region, base))
            path = displacement_path(np.random.default_rng([config.seed, b, DATASET_WALK_STREAM]),
                                     config.n_variants, config.max_shift_px, config.shift_step_px)
            for v in range(config.n_variants):
                i = b * config.n_variants + v
                distractor_rng, noise_rng = _variant_rngs(config, b, v)
                pos = base + np.r_[inverse @ path[v], 0.0]
                task = posture if posture != BOTH else REGION_TASKS[
                    (REGION_TASKS.index(region) + v) % len(REGION_TASKS)]
                count = int(distractor_rng.integers(config.min_distractors,
                                                    config.max_distractors + 1))
                names = _choose_names(config, renderer, distractor_rng, count)
                placed = sample_distractors(distractor_rng, pos[:2], names, count)
                frames = renderer.frames(task, pos, placed)
                arrays["images"][i] = resized_uint8(frames.composite)
                arrays["targets"][i] = target_image(frames.clean)
                arrays["noise_seeds"][i] = int(noise_rng.integers(2**31 - 1))
                arrays["task_ids"][i] = REGION_TASKS.index(region)
                arrays["posture_ids"][i] = REGION_TASKS.index(task)
                arrays["object_pos"][i] = pos
                arrays["object_pixel"][i] = renderer.object_pixel(task, pos)
                arrays["n_distractors"][i] = len(placed)
                bar.update()
        noise_std = renderer.noise_std
    bar.close()
    return PerceptionDataset(config=config, noise_std=noise_std,
                             seconds=time.perf_counter() - start,
                             content_hash=_content_hash(arrays), **arrays)


def build_dataset(config: DatasetConfig | None = None, progress: bool = True,
                  use_cache: bool = True) -> PerceptionDataset:
    """The dataset of ``config``: loaded from the cache if built before, else rendered + cached."""
    config = config or DatasetConfig()
    path = dataset_path(config)
    loaded = None
    if use_cache and path.exists():
        start = time.perf_counter()
        try:
            verify_digest(path)  # a flipped byte: CorruptArtefact, reported and rebuilt
            with np.load(path) as npz:
                loaded = {k: npz[k] for k in _ARRAYS}, json.loads(str(npz["meta"]))
        except CORRUPT_FILE_ERRORS as err:
            discard_corrupt(path, err)
    if loaded is not None:
        arrays, meta = loaded
        if meta.get("config") != json.loads(json.dumps(dataclasses.asdict(config))):
            raise ValueError(f"cached dataset {path} has config {meta.get('config')}, "
                             f"expected {dataclasses.asdict(config)}; delete the file")
        return PerceptionDataset(config=config, noise_std=meta["noise_std"],
                                 seconds=meta["seconds"], content_hash=meta["content_hash"],
                                 cached=True, load_seconds=time.perf_counter() - start, **arrays)
    data = render_dataset(config, progress)
    if use_cache:
        meta = {"config": dataclasses.asdict(config), "noise_std": data.noise_std,
                "seconds": data.seconds, "content_hash": data.content_hash,
                "generator_version": GENERATOR_VERSION}
        arrays = {k: getattr(data, k) for k in _ARRAYS}
        write_artefact(path, lambda p: np.savez(p, meta=np.array(json.dumps(meta)), **arrays))
    return data


__all__ = ["DatasetConfig", "Frames", "PerceptionDataset", "REGION_TASKS", "VARIANTS",
           "VariantRenderer", "base_positions", "build_dataset", "composite", "dataset_path",
           "finish_input", "render_dataset", "resized_uint8", "robust_model", "robust_pool",
           "sample_distractors", "target_image"]
