"""Which layer limits the robot tasks? Measurements that need no perception model (docs/design.md
§8, *Diagnosis*).

- ``behaviour_ceiling``: on fresh scenes, the best of ``n_prior`` decoded prior samples, chosen
  by where it acts on the empty table (grasp: the tool frame at closing time; throw: the ball's
  first landing), then executed with the object. Chosen from ``robot`` executions: what a
  perfect policy over this decoder could get; from ``sim`` executions: the same without
  adaptation to the robot.
- ``oracle_trpo``: the paper's protocol (faithful TRPO, ``n_iterations`` x 12 attempts) with
  ``f_p`` replaced by the object's true table position (normalised to [-1, 1] over the task
  region), at the paper's budget and at ``diagnosis_budget_factor`` times it.

:func:`plan` gives the measurements and :func:`diagnose` runs one; the robot stage writes them
to ``results/robot_tasks/diagnosis.csv``.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from dppt.algos import make_algorithm, train_policy
from dppt.behavior.model import BehaviorModel, behavior_model, load_behavior
from dppt.behavior.vae import decode
from dppt.network import evaluate
from dppt.policy import GaussianMLPPolicy
from dppt.protocols import RobotTasksProtocol
from dppt.seeding import DIAGNOSIS_SCENE_SEED
from dppt.sim.tasks import TASKS, make_task
from dppt.sim.tasks.base import PARK, Scene, Task
from dppt.sim.tasks.grasp import GRASP_HEIGHT
from dppt.threads import torch_threads

MEASURES = ("behaviour_ceiling", "oracle_trpo")


@dataclass(frozen=True)
class DiagnosisConfig:
    """One diagnosis measurement; :func:`diagnose` is a pure function of it."""

    task: str
    measure: str
    seed: int = 0
    n_iterations: int = 15  #: oracle_trpo only
    n_attempts: int = 12  #: per iteration (oracle_trpo)
    n_eval: int = 36  #: fresh scenes the result is measured on
    n_prior: int = 3000  #: behaviour_ceiling only
    behavior: BehaviorModel | None = None  #: None: the paper profile's model of the task
    max_kl: float = 0.01  #: oracle_trpo only
    baseline: str = "linear"  #: oracle_trpo only
    init_std: float = 1.0  #: oracle_trpo only

    @property
    def behavior_model(self) -> BehaviorModel:
        return self.behavior or behavior_model(TASKS[self.task].behaviour)


def plan(protocol: RobotTasksProtocol) -> list[DiagnosisConfig]:
    """Per task: one behaviour ceiling, and per seed an oracle at 1x and at
    ``diagnosis_budget_factor`` x the protocol's budget."""
    p = protocol
    configs = []
    for task in p.tasks:
        behavior = behavior_model(TASKS[task].behaviour, p.profile)
        configs.append(DiagnosisConfig(task, "behaviour_ceiling", 0, n_eval=p.diagnosis_n_eval,
                                       n_prior=p.diagnosis_n_prior, behavior=behavior))
        for factor in (1, p.diagnosis_budget_factor):
            configs += [DiagnosisConfig(task, "oracle_trpo", seed, factor * p.n_iterations,
                                        p.n_attempts, p.diagnosis_n_eval, behavior=behavior,
                                        max_kl=p.max_kl, baseline=p.baseline,
                                        init_std=p.init_std)
                        for seed in range(p.seeds)]
    return configs


def _aim_points(task: Task, scenes: list[Scene]) -> np.ndarray:
    """Where an ideal trajectory acts for each scene: the grasp point, or the object (throw)."""
    points = np.stack([s.object_pos for s in scenes])
    return points + [0, 0, GRASP_HEIGHT] if task.name == "grasp" else points[:, :2]


def _acted_points(task: Task, u: np.ndarray) -> np.ndarray:
    """Where each trajectory acts on the empty table (tool at closing / first landing)."""
    out = task.execute(u, Scene(0, PARK.copy()))
    return out.extra["tool_at_close"] if task.name == "grasp" else out.extra["landing"][:, :2]


def _diagnosis_scenes(task: Task, n: int) -> list[Scene]:
    """The ``n`` diagnosis scenes: seeded apart from training and Table II scenes."""
    return task.make_scenes(range(DIAGNOSIS_SCENE_SEED, DIAGNOSIS_SCENE_SEED + n))


def behaviour_ceiling(config: DiagnosisConfig) -> list[dict]:
    """The best prior sample per scene, chosen from robot and from sim executions."""
    c = config
    robot, sim = make_task(c.task, "robot"), make_task(c.task, "sim")
    vae, _ = load_behavior(c.behavior_model, progress=False)
    with torch_threads(1):
        u = decode(vae, np.random.default_rng(c.seed).standard_normal((c.n_prior,
                                                                        vae.config.latent_dim)))
    scenes = _diagnosis_scenes(robot, c.n_eval)
    aims = _aim_points(robot, scenes)
    rows = []
    for chooser in (robot, sim):
        acted = _acted_points(chooser, u)
        best = np.linalg.norm(acted[None] - aims[:, None], axis=2).argmin(axis=1)
        res = robot.execute(u[best], scenes)
        rows.append({"layer": "behaviour", "detail": f"best of {c.n_prior} prior samples, "
                     f"chosen by {chooser.world.name} executions",
                     "mean_reward": float(res.reward.mean()),
                     "success_rate": float(res.success.mean())})
    robot.close()
    sim.close()
    return rows


class OracleEpisodes:
    """Robot-world attempts whose state is the object's true (normalised) table position."""

    state_dim = 2

    def __init__(self, task: Task, vae) -> None:
        self.task, self.vae = task, vae

    def observe(self, scenes: list[Scene]) -> np.ndarray:
        self.scenes = scenes
        x0, x1, y0, y1 = self.task.region
        p = np.stack([s.object_pos[:2] for s in scenes])
        return np.column_stack([(p[:, 0] - x0) / (x1 - x0), (p[:, 1] - y0) / (y1 - y0)]) * 2 - 1

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.observe(self.task.make_scenes(rng.integers(0, 2**31 - 1, n)))

    def execute(self, actions: np.ndarray) -> Any:
        return self.task.execute(decode(self.vae, actions), self.scenes)

    def step(self, actions: np.ndarray) -> np.ndarray:
        return self.execute(actions).reward


def oracle_trpo(config: DiagnosisConfig) -> list[dict]:
    """Faithful TRPO on the true object position; the deterministic policy on fresh scenes."""
    c = config
    task = make_task(c.task, "robot")
    vae, _ = load_behavior(c.behavior_model, progress=False)
    seed = zlib.crc32(f"oracle/{c.task}/{c.seed}".encode()) % 2**31
    with torch_threads(1):
        episodes = OracleEpisodes(task, vae)
        policy = GaussianMLPPolicy(2, vae.config.latent_dim, init_std=c.init_std, seed=seed)
        trpo = make_algorithm("trpo", policy, max_kl=c.max_kl, baseline=c.baseline)
        record, policy = train_policy(episodes, trpo, c.n_iterations, c.n_attempts, seed=seed)
        out = evaluate(policy.mean_action, episodes, _diagnosis_scenes(task, c.n_eval))
    task.close()
    return [{"layer": "policy search",
             "detail": f"TRPO on the true object position, {c.n_iterations} x {c.n_attempts} "
                       "attempts, deterministic policy",
             "mean_reward": float(out.reward.mean()), "success_rate": float(out.success.mean()),
             "last_iteration_reward": float(record.mean_reward.iloc[-1])}]


def diagnose(config: DiagnosisConfig) -> pd.DataFrame:
    """Run one measurement; one row per result, with the config's keys."""
    if config.measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}, got {config.measure!r}")
    fn = behaviour_ceiling if config.measure == "behaviour_ceiling" else oracle_trpo
    key = {"task": config.task, "measure": config.measure, "seed": config.seed,
           "n_iterations": config.n_iterations if config.measure == "oracle_trpo" else 0,
           "n_eval": config.n_eval}
    return pd.DataFrame([{**key, **row} for row in fn(config)])


def summary(diagnosis: pd.DataFrame) -> pd.DataFrame:
    """Mean and spread over seeds of each (task, measure, budget, detail)."""
    keys = ["task", "layer", "measure", "n_iterations", "detail"]
    return (diagnosis.groupby(keys, sort=False)
            .agg(mean_reward=("mean_reward", "mean"), seed_min=("mean_reward", "min"),
                 seed_max=("mean_reward", "max"), success_rate=("success_rate", "mean"),
                 n_seeds=("seed", "nunique"))
            .reset_index())
