"""Grasping and ball throwing in the ``robot`` world: Fig. 6 and Table II (paper Sec. IV-C).

The full network maps one overhead image to a 2 s trajectory: ``f_p`` (spatial autoencoder,
frozen) -> ``π'`` (16-D feature points -> 5-D action, trained here) -> ``g_b`` (the grasp or the
throw VAE, frozen, trained on ``sim`` data only). Only the policy super-layer sees the robot.

Protocol, one *run* per (task, seed, perception variant, training world)::

    for iteration in range(15):                              # Algorithm 1, faithful TRPO
        12 attempts: fresh object position -> image o -> s = f_p(o) -> a ~ π'(s)
                     -> u = g_b(a) -> run u on the robot -> reward (+2 / +1 / ...)
        update π' with the 12 triples
    Table II: the deterministic policy μ(s), 12 fresh attempts each with no, known and
    unknown distractors (placed physically in the scene)

Beyond the paper: ≥ 3 seeds (the paper ran one) with bootstrap intervals, the ``robust``
perception variant, and a *sim-to-robot* row: the policy trained in ``sim`` (nominal dynamics,
clean camera) and evaluated unchanged in ``robot`` (``trained_in = sim``), against the policy
trained on the robot (``trained_in = robot``): what the policy layer absorbs.

Choices: evaluation scenes are seeded apart from training scenes (``EVAL_SEED_OFFSET``) and are
the same for every run of a seed, so conditions and variants are compared on identical object
positions; the "paper" column of Table II is filled for the paper's configuration only
(``perception_variant == "paper"``, ``trained_in == "robot"``).
"""

from __future__ import annotations

import argparse
import functools
import time
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from dppt.algos import make_algorithm
from dppt.behavior.model import load_behavior
from dppt.experiments.reaching import bootstrap_ci
from dppt.io import git_commit, machine, write_csv, write_json
from dppt.network import DeepPredictivePolicy
from dppt.policy import GaussianMLPPolicy, train_policy
from dppt.sim.tasks import DISTRACTOR_FAMILIES, make_task
from dppt.sim.tasks.base import Scene, Task
from dppt.threads import torch_threads

TASKS = ("grasp", "throw")
PERCEPTION_VARIANTS = ("paper", "robust")
TRAIN_WORLDS = ("robot", "sim")
EVAL_SEED_OFFSET = 1_000_003
#: paper Table II (SPEC §8): mean reward with no / known / unknown distractors
PAPER_TABLE2 = {"throw": (1.58, 1.58, 0.83), "grasp": (1.13, 1.11, 0.61)}


@dataclass(frozen=True)
class RobotProfile:
    """Sizes of a profile (the protocol is the paper's)."""

    behavior: str  #: profile passed to ``load_behavior``
    perception: str  #: profile passed to ``load_perception``
    n_iterations: int
    n_attempts: int  #: per iteration
    n_eval: int  #: deterministic attempts per distractor condition
    seeds: int


PROFILES = {
    "tiny": RobotProfile("tiny", "tiny", n_iterations=2, n_attempts=4, n_eval=3, seeds=1),
    "quick": RobotProfile("quick", "quick", n_iterations=15, n_attempts=12, n_eval=12, seeds=1),
    "paper": RobotProfile("paper", "paper", n_iterations=15, n_attempts=12, n_eval=12, seeds=3),
}


@dataclass(frozen=True)
class RunConfig:
    """Everything one run depends on; :func:`run` is a pure function of it."""

    task: str
    seed: int
    perception_variant: str = "paper"
    trained_in: str = "robot"
    n_iterations: int = 15
    n_attempts: int = 12
    n_eval: int = 12
    behavior_profile: str = "paper"
    perception_profile: str = "paper"

    @property
    def key(self) -> dict[str, Any]:
        return {"task": self.task, "seed": self.seed,
                "perception_variant": self.perception_variant, "trained_in": self.trained_in}


class RobotEpisodes:
    """Attempts of a task through the full network (the ``Episodes`` protocol).

    ``reset`` draws fresh object positions, renders the overhead image of each scene and
    encodes it (``s = f_p(o)``); ``step`` decodes the actions and executes them.
    """

    def __init__(self, task: Task, network: DeepPredictivePolicy,
                 distractors: str = "none") -> None:
        self.task, self.network, self.distractors = task, network, distractors
        self.state_dim = 2 * 8
        self.scenes: list[Scene] = []
        self.outcomes: list[Any] = []

    def observe(self, scenes: list[Scene]) -> np.ndarray:
        self.scenes = scenes
        return self.network.states(np.stack([self.task.observe(s).image for s in scenes]))

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        seeds = rng.integers(0, 2**31 - 1, n)
        return self.observe(self.task.make_scenes(seeds, self.distractors))

    def step(self, actions: np.ndarray) -> np.ndarray:
        out = self.task.execute(self.network.trajectories(actions), self.scenes)
        self.outcomes.append(out)
        return out.reward


@functools.lru_cache(maxsize=4)
def load_perception(variant: str, profile: str, seed: int = 0):
    """The trained (frozen) spatial autoencoder of a dataset variant (``paper``/``robust``).

    The model ``dppt train-perception`` trains and evaluates (trained first if not cached).
    """
    from dppt.perception.cli import load_trained

    return load_trained(variant, profile, seed)


@dataclass
class RunResult:
    config: RunConfig
    curves: pd.DataFrame  #: one row per training iteration
    evaluation: pd.DataFrame  #: one row per attempt of the deterministic policy
    seconds: float


def run(config: RunConfig) -> RunResult:
    """Train the policy super-layer with faithful TRPO and evaluate the deterministic policy."""
    start = time.perf_counter()
    c = config
    train_task, eval_task = make_task(c.task, c.trained_in), make_task(c.task, "robot")
    behavior, _ = load_behavior(train_task.behaviour, c.behavior_profile, progress=False)
    perception = load_perception(c.perception_variant, c.perception_profile)
    seed = zlib.crc32(f"{c.task}/{c.seed}".encode()) % 2**31
    with torch_threads(1):
        policy = GaussianMLPPolicy(16, behavior.config.latent_dim, seed=seed)
        network = DeepPredictivePolicy(perception, policy, behavior)
        episodes = RobotEpisodes(train_task, network)
        record, policy = train_policy(episodes, make_algorithm("trpo", policy), c.n_iterations,
                                      c.n_attempts, seed=seed)
        rows = []
        for condition in DISTRACTOR_FAMILIES:
            seeds = EVAL_SEED_OFFSET + 1000 * c.seed + np.arange(c.n_eval)
            attempts = RobotEpisodes(eval_task, network, condition)
            states = attempts.observe(eval_task.make_scenes(seeds, condition))
            out = eval_task.execute(network.trajectories(policy.mean_action(states)),
                                    attempts.scenes)
            for i, scene in enumerate(attempts.scenes):
                rows.append({"distractors": condition, "attempt": i, "scene_seed": scene.seed,
                             "reward": out.reward[i], "success": bool(out.success[i])})
    train_task.close()
    eval_task.close()
    key = pd.DataFrame([c.key])
    curves = key.merge(record[["iteration", "mean_reward", "std_reward", "policy_std", "kl"]],
                       how="cross")
    evaluation = key.merge(pd.DataFrame(rows), how="cross")
    return RunResult(c, curves, evaluation, time.perf_counter() - start)


def plan(profile: str = "paper", seeds: int | None = None, tasks: Sequence[str] | None = None,
         perception_variants: Sequence[str] | None = None,
         trained_in: Sequence[str] | None = None) -> list[RunConfig]:
    """Validate arguments (ValueError naming the parameter) and list the runs."""
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {tuple(PROFILES)}, got {profile!r}")
    p = PROFILES[profile]
    n_seeds = p.seeds if seeds is None else seeds
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int | np.integer) or n_seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")

    def names(param: str, values, allowed):
        values = allowed if values is None else tuple(values)
        bad = [v for v in values if v not in allowed]
        if bad or not values:
            raise ValueError(f"{param} must be among {allowed}, got {bad or list(values)}")
        return values

    tasks = names("tasks", tasks, TASKS)
    variants = names("perception_variants", perception_variants, PERCEPTION_VARIANTS)
    worlds = names("trained_in", trained_in, TRAIN_WORLDS)
    runs = []
    for task in tasks:
        for seed in range(int(n_seeds)):
            for variant in variants:
                for world in worlds:
                    if world == "sim" and variant != "paper":
                        continue  # the sim-to-robot row uses the paper's perception
                    runs.append(RunConfig(task, seed, variant, world, p.n_iterations,
                                          p.n_attempts, p.n_eval, p.behavior, p.perception))
    return runs


def table2(evaluation: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """Table II: mean reward over attempts and seeds, std, bootstrap CI over seeds, paper value."""
    keys = ["task", "distractors", "perception_variant", "trained_in"]
    rows = []
    for group, frame in evaluation.groupby(keys, sort=False):
        per_seed = frame.groupby("seed")["reward"].mean().to_numpy()
        rng = np.random.default_rng([seed, zlib.crc32("/".join(group).encode())])
        low, high = bootstrap_ci(per_seed, rng) if len(per_seed) > 1 else (np.nan, np.nan)
        task, distractors, variant, world = group
        paper = (PAPER_TABLE2[task][DISTRACTOR_FAMILIES.index(distractors)]
                 if variant == "paper" and world == "robot" else np.nan)
        rows.append({**dict(zip(keys, group, strict=True)), "mean_reward": frame.reward.mean(),
                     "std": frame.reward.std(ddof=0), "ci_low": low, "ci_high": high,
                     "success_rate": frame.success.mean(), "n_attempts": len(frame),
                     "n_seeds": frame.seed.nunique(), "paper": paper})
    return pd.DataFrame(rows)


def fig6(curves: pd.DataFrame, path: Path) -> Path:
    """Fig. 6: reward of the stochastic policy per iteration (mean ± band over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dppt.io import atomic_write

    main = curves[(curves.perception_variant == "paper") & (curves.trained_in == "robot")]
    fig, ax = plt.subplots(figsize=(5, 3.4))
    for task, frame in main.groupby("task"):
        stats = frame.groupby("iteration")["mean_reward"].agg(["mean", "min", "max"])
        ax.plot(stats.index + 1, stats["mean"], "-o", ms=3, label=f"{task} (TRPO)")
        ax.fill_between(stats.index + 1, stats["min"], stats["max"], alpha=0.2)
    ax.set_xlabel("iteration (12 attempts each)")
    ax.set_ylabel("mean reward (stochastic policy)")
    ax.set_title("Fig. 6: training on the robot (band: min-max over seeds)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=100, format="png"))
    plt.close(fig)
    return path


def run_all(runs: list[RunConfig], out: Path, profile: str, progress: bool = True) -> dict:
    """Run every configuration and write curves, Table II, Fig. 6 and provenance."""
    start = time.perf_counter()
    results = [run(c) for c in tqdm(runs, desc="robot tasks", disable=not progress)]
    curves = pd.concat([r.curves for r in results], ignore_index=True)
    evaluation = pd.concat([r.evaluation for r in results], ignore_index=True)
    table = table2(evaluation)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "curves.csv", curves)
    write_csv(out / "evaluation.csv", evaluation)
    write_csv(out / "table2.csv", table)
    fig6(curves, out / "fig6.png")
    provenance = {"git_commit": git_commit(), "profile": profile, "machine": machine(),
                  "seeds": sorted({c.seed for c in runs}), "runs": [asdict(c) for c in runs],
                  "run_seconds": [r.seconds for r in results],
                  "duration_seconds": time.perf_counter() - start}
    write_json(out / "provenance.json", provenance)
    return {"table2": table, "curves": curves, "provenance": provenance}


def register(sub: argparse._SubParsersAction) -> None:
    """``dppt robot-tasks [--profile ...] [--seeds N] [--tasks ...] [--out DIR]``."""

    def main(args: argparse.Namespace) -> int:
        runs = plan(args.profile, args.seeds, args.tasks, args.perception_variants,
                    args.trained_in)
        result = run_all(runs, Path(args.out), args.profile)
        print(result["table2"].to_string(index=False, float_format="%.2f"))
        print(f"{len(runs)} runs in {result['provenance']['duration_seconds']:.0f} s")
        return 0

    cmd = sub.add_parser("robot-tasks", help="grasping and throwing: Fig. 6 and Table II")
    cmd.add_argument("--profile", choices=tuple(PROFILES), default="paper")
    cmd.add_argument("--seeds", type=int)
    cmd.add_argument("--tasks", nargs="+")
    cmd.add_argument("--perception-variants", nargs="+", dest="perception_variants")
    cmd.add_argument("--trained-in", nargs="+", dest="trained_in")
    cmd.add_argument("--out", default="results/robot_tasks")
    cmd.set_defaults(func=main)
