"""Behaviour datasets: blind-controller trajectories executed in ``sim``, with their outcomes.

10 000 trajectories per behaviour (paper Sec. III-B), executed only in the ``sim`` world (the
paper's Gazebo), batched through ``mujoco.rollout``. The outcome stored with each trajectory is
what the coverage metric needs: the final tool-frame position (``grasp``) or the ball's first
landing point (``throw``). Datasets are cached outside git under a key that hashes the generator
config, size, seed and the scene description, so a changed config regenerates instead of
loading a stale file; the file is checked against its SHA-256 digest on load (a corrupt one is
reported and rebuilt).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from dppt.behavior.blind import (
    BEHAVIOURS,
    GraspBlindConfig,
    ThrowBlindConfig,
    grasp_trajectories,
    throw_trajectories,
)
from dppt.fingerprint import code_fingerprint
from dppt.io import (
    CORRUPT_FILE_ERRORS,
    cache_dir,
    config_hash,
    discard_corrupt,
    verify_digest,
    write_artefact,
)
from dppt.sim import arm
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import PARK, Scene
from dppt.sim.worlds import scene_xml_path

BATCH = 500  #: trajectories per executed batch (progress granularity)


@dataclass
class TrajectoryDataset:
    """Trajectories ``[N, 20, 7]`` (rad/s) and outcomes ``[N, 3]`` (m) of one behaviour."""

    behavior: str
    trajectories: np.ndarray
    outcomes: np.ndarray
    key: str
    seconds: float = 0.0  #: how long generating it took (also when loaded from the cache)

    def __len__(self) -> int:
        return len(self.trajectories)

    def split(self, held_out: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Indices (train, held-out), a fixed random split."""
        idx = np.random.default_rng(seed).permutation(len(self))
        k = int(round(held_out * len(self)))
        return np.sort(idx[k:]), np.sort(idx[:k])


def blind_config(behavior: str) -> GraspBlindConfig | ThrowBlindConfig:
    if behavior not in BEHAVIOURS:
        raise ValueError(f"behavior must be one of {BEHAVIOURS}, got {behavior!r}")
    return GraspBlindConfig() if behavior == "grasp" else ThrowBlindConfig()


#: behaviour outcomes are measured on an empty table: the task object is parked out of the way
#: (a throw's landing point should not depend on hitting it; and no resting contacts to simulate)
OUTCOME_SCENE = Scene(0, PARK.copy())


def outcomes_of(behavior: str, trajectories: np.ndarray, task=None) -> np.ndarray:
    """Execute trajectories in ``sim`` on the empty table; return their outcomes ``[N, 3]``."""
    own = task is None
    task = task or make_task("reach" if behavior == "grasp" else "throw", "sim")
    out = task.execute(trajectories, OUTCOME_SCENE)
    if own:
        task.close()
    return out.tool_final if behavior == "grasp" else out.extra["landing"]


def dataset_key(behavior: str, n: int, seed: int, config=None) -> str:
    config = config or blind_config(behavior)
    scene = hashlib.sha256(Path(scene_xml_path()).read_bytes()).hexdigest()
    # the reach task always parked the object; throw outcomes moved to the empty table later
    extra = ("empty-table outcomes",) if behavior == "throw" else ()
    code = code_fingerprint(["dppt.behavior.dataset"])
    return config_hash(behavior, n, seed, config, scene, arm.HOME_QPOS, *extra, code)


def build_dataset(behavior: str, n: int = 10_000, seed: int = 0, config=None,
                  progress: bool = True, use_cache: bool = True) -> TrajectoryDataset:
    """Generate (or load from the cache) ``n`` blind trajectories of ``behavior`` with outcomes."""
    config = config or blind_config(behavior)
    if n <= 0:
        raise ValueError(f"n must be a positive number of trajectories, got {n}")
    key = dataset_key(behavior, n, seed, config)
    path = cache_dir() / "behavior" / f"{behavior}-{key}.npz"
    if use_cache and path.exists():
        try:
            verify_digest(path)  # a flipped byte: CorruptArtefact, reported and rebuilt
            with np.load(path) as f:
                return TrajectoryDataset(behavior, f["trajectories"], f["outcomes"], key,
                                         float(f["seconds"]) if "seconds" in f else 0.0)
        except CORRUPT_FILE_ERRORS as err:
            discard_corrupt(path, err)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    u = (grasp_trajectories(n, rng, config) if behavior == "grasp"
         else throw_trajectories(n, rng, config))
    task = make_task("reach" if behavior == "grasp" else "throw", "sim")
    outcomes = np.empty((n, 3))
    for start in tqdm(range(0, n, BATCH), desc=f"{behavior} dataset (sim)", disable=not progress,
                      unit="batch"):
        outcomes[start:start + BATCH] = outcomes_of(behavior, u[start:start + BATCH], task)
    task.close()
    ds = TrajectoryDataset(behavior, u.astype(np.float32), outcomes.astype(np.float32), key,
                           time.perf_counter() - t0)
    if use_cache:
        write_artefact(path, lambda p: np.savez(p, trajectories=ds.trajectories,
                                                outcomes=ds.outcomes, seconds=ds.seconds))
    return ds
