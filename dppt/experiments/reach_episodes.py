"""The reaching task's episode source: targets, states and batched episodes (paper Sec. IV-B;
docs/design.md §4 and §8, *Reaching*).

:func:`trial_targets` gives a trial's 25 training and 25 novel targets (m, on the table),
seeded by ``(seed, trial)`` alone, in ``Reach.region`` or a smaller region of the same shape
and centre (:func:`target_region`); :func:`normalise` maps a target's table (x, y) to the
policy's state in [-1, 1]² over that region; :class:`ReachEpisodes` runs batches of
episodes on fixed targets for :func:`dppt.algos.train_policy` (actions → trajectories →
``sim`` rollouts → the reward in decimetres) and logs the learning curves; :func:`evaluate`
scores a deterministic policy once on every target.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from dppt.network import evaluate as evaluate_policy
from dppt.seeding import REACH_TARGETS_STREAM
from dppt.sim.tasks.base import TABLE_Z, Outcome, Scene, Task
from dppt.sim.tasks.reach import REWARD_TYPES, Reach

NOVEL_MIN_DISTANCE = 0.01  #: m; novel targets keep this far from every training target
Region = tuple[float, float, float, float]  #: (x0, x1, y0, y1), m on the table


def target_region(area: float = 1.0) -> Region:
    """``Reach.region`` (``area`` 1) or the region of ``area`` times its area around its centre,
    with the same aspect ratio (the reaching factors of docs/behavior-study.md)."""
    if not 0 < area <= 1:
        raise ValueError(f"area must be a fraction in (0, 1], got {area!r}")
    if area == 1:
        return Reach.region
    x0, x1, y0, y1 = Reach.region
    cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, np.sqrt(area) / 2
    return (cx - half * (x1 - x0), cx + half * (x1 - x0), cy - half * (y1 - y0),
            cy + half * (y1 - y0))


def trial_targets(seed: int, trial: int, n_targets: int = 25,
                  region: Region = Reach.region) -> tuple[np.ndarray, np.ndarray]:
    """The trial's training and novel targets ``[n, 3]`` (m, on the table), disjoint."""
    rng = np.random.default_rng([int(seed), int(trial), REACH_TARGETS_STREAM])
    x0, x1, y0, y1 = region

    def draw() -> np.ndarray:
        return np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), TABLE_Z])

    training = np.stack([draw() for _ in range(n_targets)])
    novel: list[np.ndarray] = []
    while len(novel) < n_targets:
        p = draw()
        if np.min(np.linalg.norm(training[:, :2] - p[:2], axis=1)) >= NOVEL_MIN_DISTANCE:
            novel.append(p)
    return training, np.stack(novel)


def normalise(targets: np.ndarray, region: Region = Reach.region) -> np.ndarray:
    """Table (x, y) of targets ``[n, >=2]`` → states in [-1, 1]² over ``region``."""
    x0, x1, y0, y1 = region
    lo, hi = np.array([x0, y0]), np.array([x1, y1])
    return 2.0 * (np.asarray(targets, dtype=np.float64)[:, :2] - lo) / (hi - lo) - 1.0


class ReachEpisodes:
    """Reaching as a batched :class:`dppt.algos.train.Episodes` source over fixed targets.

    ``reset(n, rng)`` picks ``n`` targets: consecutive random permutations of all of them (with
    n = number of targets: each target once); ``step(actions)`` maps the actions to trajectories
    (``to_trajectory``: g_b, or the scaled identity of the ablation), executes them in one batch
    and returns the ``reward_type`` reward. Every step is logged for the learning curves.
    States are the targets normalised over ``region`` (:func:`normalise`).
    """

    state_dim = 2

    def __init__(self, task: Task, targets: np.ndarray, reward_type: str,
                 to_trajectory: Callable[[np.ndarray], np.ndarray],
                 region: Region = Reach.region) -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
        self.task, self.reward_type, self.to_trajectory = task, reward_type, to_trajectory
        self.targets = np.asarray(targets, dtype=np.float64)
        self.states = normalise(self.targets, region)
        self.scenes = [Scene(i, t) for i, t in enumerate(self.targets)]
        self.log: list[dict[str, Any]] = []
        self._picked: np.ndarray | None = None

    def order(self, n: int, rng: np.random.Generator) -> np.ndarray:
        k = len(self.targets)
        return np.concatenate([rng.permutation(k) for _ in range(-(-n // k))])[:n]

    def select(self, indices: np.ndarray) -> np.ndarray:
        """Set up episodes on the targets ``indices``; return their states."""
        self._picked = np.asarray(indices, dtype=int)
        return self.states[self._picked].copy()

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.select(self.order(n, rng))

    def observe(self, indices: np.ndarray) -> np.ndarray:
        """Set up one episode per target index (:func:`dppt.network.evaluate`)."""
        return self.select(indices)

    def execute(self, actions: np.ndarray) -> Outcome:
        """Run the selected episodes without logging them (:func:`dppt.network.evaluate`)."""
        return self.run(self._picked, actions)

    def run(self, indices: np.ndarray, actions: np.ndarray) -> Outcome:
        """Execute ``to_trajectory(actions)`` on the targets ``indices`` (not logged)."""
        u = self.to_trajectory(np.asarray(actions, dtype=np.float64))
        return self.task.execute(u, [self.scenes[i] for i in indices])

    def step(self, actions: np.ndarray) -> np.ndarray:
        if self._picked is None:
            raise ValueError("call reset(n, rng) before step(actions)")
        out = self.run(self._picked, actions)
        self.log.append({"continuous": out.extra["continuous"], "discrete": out.extra["discrete"],
                         "velocity_clipped": out.velocity_clipped,
                         "position_clipped": out.position_clipped})
        self._picked = None
        return out.extra[self.reward_type].copy()

    def curves(self, n_episodes: int) -> pd.DataFrame:
        """Per-iteration statistics of the logged (stochastic) episodes, ``n_episodes`` each."""
        rows: list[dict[str, Any]] = []
        done = 0
        for entry in self.log:
            iteration = done // n_episodes
            if iteration == len(rows):
                rows.append({"iteration": iteration, "continuous": [], "discrete": [],
                             "velocity_clipped": 0, "position_clipped": 0})
            row = rows[iteration]
            for key in ("continuous", "discrete"):
                row[key].extend(entry[key])
            row["velocity_clipped"] += entry["velocity_clipped"]
            row["position_clipped"] += entry["position_clipped"]
            done += len(entry["continuous"])
        records = []
        for row in rows:
            r = np.asarray(row[self.reward_type])
            records.append({
                "iteration": row["iteration"],
                "episodes": (row["iteration"] + 1) * n_episodes,
                "mean_reward": r.mean(), "std_reward": r.std(),
                "mean_continuous": np.mean(row["continuous"]),
                "mean_discrete": np.mean(row["discrete"]),
                "velocity_clipped": row["velocity_clipped"],
                "position_clipped": row["position_clipped"]})
        return pd.DataFrame.from_records(records)


def evaluate(act: Callable[[np.ndarray], np.ndarray], episodes: ReachEpisodes) -> pd.DataFrame:
    """The deterministic policy ``act`` (e.g. μ(s)) once on every target of ``episodes``.

    One row per target: ``target``, ``x``, ``y``, ``distance_cm``, ``continuous``, ``discrete``,
    and the batch's clipping counts.
    """
    indices = np.arange(len(episodes.targets))
    out = evaluate_policy(act, episodes, indices)
    distance = np.linalg.norm(out.tool_final[:, :2] - episodes.targets[:, :2], axis=1)
    return pd.DataFrame({"target": indices, "x": episodes.targets[:, 0],
                         "y": episodes.targets[:, 1], "distance_cm": 100 * distance,
                         "continuous": out.extra["continuous"], "discrete": out.extra["discrete"],
                         "velocity_clipped": out.velocity_clipped,
                         "position_clipped": out.position_clipped})


__all__ = ["NOVEL_MIN_DISTANCE", "ReachEpisodes", "Region", "evaluate", "normalise",
           "target_region", "trial_targets"]
