"""Which layer limits the robot tasks? Two measurements that need no perception model.

- ``behaviour_ceiling``: for fresh grasp scenes, the best of N decoded prior samples, chosen by
  where the tool frame is at closing time (executed without the object), then executed with
  the object. Chosen from ``robot`` paths: what a perfect policy over this decoder could get;
  chosen from ``sim`` paths: the same without any adaptation to the robot.
- ``oracle_state_trpo``: the paper's protocol (faithful TRPO, 15 x 12 attempts) with the
  perception layer replaced by the object's true table position (normalised to [-1, 1] over
  the task region): what policy search achieves with perfect perception.

``dppt robot-diagnostics`` prints both (issue 7 asks for a measured diagnosis when Table II
falls short of the paper).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dppt.algos import make_algorithm
from dppt.behavior.model import load_behavior
from dppt.behavior.vae import decode
from dppt.policy import GaussianMLPPolicy, train_policy
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import PARK, Scene
from dppt.sim.tasks.grasp import GRASP_HEIGHT


def behaviour_ceiling(profile: str = "paper", n_prior: int = 3000, n_scenes: int = 36,
                      seed: int = 0) -> dict[str, float]:
    vae, _ = load_behavior("grasp", profile, progress=False)
    u = decode(vae, np.random.default_rng(seed).standard_normal((n_prior, 5)))
    robot, sim = make_task("grasp", "robot"), make_task("grasp", "sim")
    scenes = robot.make_scenes(range(500, 500 + n_scenes))
    grasp_points = np.stack([s.object_pos + [0, 0, GRASP_HEIGHT] for s in scenes])
    out = {}
    for chooser in (robot, sim):
        path = chooser.execute(u, Scene(0, PARK.copy())).extra["tool_at_close"]
        best = np.linalg.norm(path[None] - grasp_points[:, None], axis=2).argmin(axis=1)
        res = robot.execute(u[best], scenes)
        name = f"chosen_by_{chooser.world.name}"
        out[f"{name}_mean_reward"] = float(res.reward.mean())
        out[f"{name}_success"] = float(res.success.mean())
    robot.close()
    sim.close()
    return out


class OracleEpisodes:
    """Robot-world attempts whose state is the object's true (normalised) table position."""

    state_dim = 2

    def __init__(self, task, vae) -> None:
        self.task, self.vae = task, vae

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        self.scenes = self.task.make_scenes(rng.integers(0, 2**31 - 1, n))
        x0, x1, y0, y1 = self.task.region
        p = np.stack([s.object_pos[:2] for s in self.scenes])
        return np.column_stack([(p[:, 0] - x0) / (x1 - x0), (p[:, 1] - y0) / (y1 - y0)]) * 2 - 1

    def step(self, actions: np.ndarray) -> np.ndarray:
        return self.task.execute(decode(self.vae, actions), self.scenes).reward


def oracle_state_trpo(task_name: str, profile: str = "paper", seeds: int = 2,
                      n_iterations: int = 15, n_attempts: int = 12,
                      n_eval: int = 36) -> dict[str, float]:
    task = make_task(task_name, "robot")
    vae, _ = load_behavior(task.behaviour, profile, progress=False)
    first, last, det = [], [], []
    torch.set_num_threads(1)
    for seed in range(seeds):
        episodes = OracleEpisodes(task, vae)
        record, policy = train_policy(episodes, make_algorithm(
            "trpo", GaussianMLPPolicy(2, 5, seed=seed)), n_iterations, n_attempts, seed=seed)
        first.append(record.mean_reward.iloc[:3].mean())
        last.append(record.mean_reward.iloc[-3:].mean())
        states = episodes.reset(n_eval, np.random.default_rng(10_000 + seed))
        det.append(episodes.step(policy.mean_action(states)).mean())
    task.close()
    return {"first_3_iterations": float(np.mean(first)), "last_3_iterations": float(np.mean(last)),
            "deterministic": float(np.mean(det)), "seeds": seeds}


def register(sub: argparse._SubParsersAction) -> None:
    def main(args: argparse.Namespace) -> int:
        print("behaviour ceiling (grasp, robot):", behaviour_ceiling(args.profile))
        for task in ("grasp", "throw"):
            print(f"oracle-state TRPO ({task}, robot):", oracle_state_trpo(task, args.profile))
        return 0

    cmd = sub.add_parser("robot-diagnostics", help="which layer limits the robot tasks")
    cmd.add_argument("--profile", choices=("tiny", "quick", "paper"), default="paper")
    cmd.set_defaults(func=main)
