"""Grasping and ball throwing in the ``robot`` world: Fig. 7 and Table II (paper Sec. IV-C;
docs/design.md §8, *Robot tasks*).

The full network maps one overhead image to a 2 s trajectory: ``f_p`` (frozen) → ``π'``
(16 feature points → 5-D action, trained by the run's policy search) → ``g_b`` (the task's VAE
decoder, frozen). One *run* per (policy search, regime, task, seed, perception variant,
training world) (:class:`RunConfig`, :func:`plan`; :func:`efficiency_plan` for the
data-efficiency runs): :func:`run` trains π' for ``n_iterations`` × ``n_attempts`` attempts on
the scenes of :func:`training_stream` and scores μ(s) on ``n_eval`` scenes per distractor
condition (``CONDITIONS``), the same for every run of a seed (:func:`eval_seeds`); states come
from :mod:`dppt.experiments.observations`. Regimes: ``whole_region`` or ``paper``
(``RobotTasksProtocol.paper_placement``). ``trained_in = sim`` trains with the nominal world and
clean camera and evaluates unchanged in ``robot``. Tables: :func:`table2` (mean over attempts
and seeds, t 95 % interval over seeds, ``PAPER_TABLE2`` beside the paper configuration),
:func:`efficiency`, :func:`attempts_to_paper`; the figures: :mod:`dppt.experiments.figures`.
"""

from __future__ import annotations

import functools
import itertools
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from dppt.algos import make_algorithm, train_policy
from dppt.behavior.model import BehaviorModel, behavior_model, load_behavior
from dppt.experiments.observations import (
    Batch,
    Observer,
    frozen_perception,
    perception_key,
    training_batch,
)
from dppt.network import DeepPredictivePolicy, evaluate
from dppt.perception import benchmark
from dppt.policy import GaussianMLPPolicy
from dppt.protocols import ROBOT_TASKS, PerceptionProtocol, RobotTasksProtocol
from dppt.seeding import EVAL_SEED_OFFSET, EVAL_SEED_STRIDE
from dppt.sim.tasks import DISTRACTOR_FAMILIES
from dppt.sim.tasks import TASKS as TASK_CLASSES
from dppt.sim.tasks.base import Scene, Task
from dppt.stats import t_interval
from dppt.threads import torch_threads

TASKS = ROBOT_TASKS
#: Table II's distractor conditions: none / known / unknown and the held-out benchmark
CONDITIONS = (*DISTRACTOR_FAMILIES, benchmark.FAMILY)
#: paper Table II (docs/design.md §8): mean reward with no / known / unknown distractors
PAPER_TABLE2 = {"throw": (1.58, 1.58, 0.83), "grasp": (1.13, 1.11, 0.61)}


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
    behavior: BehaviorModel | None = None  #: None: the paper profile's model of the task
    #: the perception model's protocol, or a profile name (its default protocol)
    perception_profile: str | PerceptionProtocol = "paper"
    max_kl: float = 0.01  #: faithful TRPO's step size (plus searches use their own defaults)
    baseline: str = "linear"  #: faithful TRPO's baseline (likewise)
    init_std: float = 1.0
    placement: str = "whole_region"  #: where the object stands (``dppt.sim.tasks.PLACEMENTS``)
    regime: str = "whole_region"  #: Table II's regime label of this placement
    eval_iterations: tuple[int, ...] = ()  #: also evaluate after these many iterations
    #: distractor conditions evaluated: the task's families and the held-out benchmark
    conditions: tuple[str, ...] = CONDITIONS
    #: ``trpo`` (faithful, with the knobs above) or a plus algorithm with its own defaults
    policy_search: str = "trpo"
    part: str = "table2"  #: the output the run feeds (``table2`` or ``efficiency``)

    @property
    def key(self) -> dict[str, Any]:
        return {"regime": self.regime, "task": self.task, "seed": self.seed,
                "perception_variant": self.perception_variant, "trained_in": self.trained_in,
                "policy_search": self.policy_search}

    @property
    def behavior_model(self) -> BehaviorModel:
        return self.behavior or behavior_model(TASK_CLASSES[self.task].behaviour)


class RobotEpisodes:
    """Attempts of a task through the full network (the ``Episodes`` protocol).

    ``reset`` takes the next training iteration's scenes from ``stream`` (iteration, n ->
    :class:`~dppt.experiments.observations.Batch`; the policy search's generator draws none of
    them) and their states ``s = f_p(o)`` from ``observer``; ``step`` decodes the actions and
    executes them. ``observe`` sets up given scenes (an evaluation's).
    """

    def __init__(self, task: Task, network: DeepPredictivePolicy, observer: Observer,
                 stream: Callable[[int, int], Batch] | None = None) -> None:
        self.task, self.network, self.observer, self.stream = task, network, observer, stream
        self.state_dim = 2 * 8
        self.iteration = 0
        self.scenes: list[Scene] = []
        self.outcomes: list[Any] = []

    def observe(self, batch: Batch) -> np.ndarray:
        self.scenes = self.observer.scenes(batch)
        return self.observer.states(batch)

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.stream is None:
            raise ValueError("these episodes have no scene stream; use observe(batch)")
        batch = self.stream(self.iteration, n)
        self.iteration += 1
        return self.observe(batch)

    def execute(self, actions: np.ndarray) -> Any:
        """Decode and run the observed scenes' episodes; the whole outcome."""
        return self.task.execute(self.network.trajectories(actions), self.scenes)

    def step(self, actions: np.ndarray) -> np.ndarray:
        out = self.execute(actions)
        self.outcomes.append(out)
        return out.reward


@dataclass
class RunResult:
    config: RunConfig
    curves: pd.DataFrame  #: one row per training iteration
    evaluation: pd.DataFrame  #: one row per attempt of the deterministic policy
    seconds: float
    renders: int = 0  #: scenes this run rendered (the rest came from the observation store)


def eval_seeds(config: RunConfig) -> np.ndarray:
    """The evaluation scenes' seeds of a run: the same for every run of a seed (every task,
    placement, condition and budget), apart from every training scene."""
    return EVAL_SEED_OFFSET + EVAL_SEED_STRIDE * config.seed + np.arange(config.n_eval)


def training_stream(config: RunConfig) -> Callable[[int, int], Batch]:
    """The run's training scenes: iteration, n -> the batch (a stream per task, placement,
    seed and iteration; the same for every policy search, perception variant and world)."""
    c = config
    return functools.partial(training_batch, c.task, c.trained_in, c.placement, c.seed)


def evaluation_batches(config: RunConfig) -> dict[str, Batch]:
    """The run's evaluation scenes, per distractor condition (always in the robot world)."""
    seeds = tuple(int(s) for s in eval_seeds(config))
    return {condition: Batch(config.task, "robot", config.placement, condition, seeds)
            for condition in config.conditions}


def batches(config: RunConfig) -> list[Batch]:
    """Every scene batch a run observes, in the order it observes them."""
    stream = training_stream(config)
    return ([stream(i, config.n_attempts) for i in range(config.n_iterations)]
            + list(evaluation_batches(config).values()))


def run(config: RunConfig, shared: bool = True) -> RunResult:
    """Train the policy super-layer (faithful TRPO or ``policy_search``) and evaluate μ(s).

    The deterministic policy is evaluated after ``n_iterations`` and after each of
    ``eval_iterations`` (the same run read at smaller budgets: evaluating does not touch the
    training's random streams), on the same fresh scenes each time (observed once); column
    ``attempts``. ``shared=False`` renders every observation afresh with tasks of the run's
    own (the per-trial path ``dppt bench`` compares with); the results are the same.
    """
    start = time.perf_counter()
    c = config
    behavior, _ = load_behavior(c.behavior_model, progress=False)
    perception = frozen_perception(c.perception_variant, c.perception_profile)
    observer = Observer(perception, perception_key(c.perception_variant, c.perception_profile),
                        shared)
    train_batch = training_stream(c)(0, c.n_attempts)
    seed = zlib.crc32(f"{c.task}/{c.seed}".encode()) % 2**31
    with torch_threads(1):
        policy = GaussianMLPPolicy(16, behavior.config.latent_dim, init_std=c.init_std,
                                   seed=seed)
        network = DeepPredictivePolicy(perception, policy, behavior)
        episodes = RobotEpisodes(observer.task(train_batch), network, observer,
                                 training_stream(c))
        algorithm = (make_algorithm("trpo", policy, max_kl=c.max_kl, baseline=c.baseline)
                     if c.policy_search == "trpo" else make_algorithm(c.policy_search, policy))
        rows: list[dict[str, Any]] = []
        checkpoints = set(c.eval_iterations) | {c.n_iterations}
        evaluations = {condition: (RobotEpisodes(observer.task(batch), network, observer), batch)
                       for condition, batch in evaluation_batches(c).items()}

        def evaluate_at(done: int, policy: GaussianMLPPolicy) -> None:
            if done not in checkpoints:
                return
            for condition, (attempts, batch) in evaluations.items():
                out = evaluate(policy.mean_action, attempts, batch)  # observed once per run
                for i, scene in enumerate(attempts.scenes):
                    rows.append({"attempts": done * c.n_attempts, "distractors": condition,
                                 "attempt": i, "scene_seed": scene.seed,
                                 "reward": out.reward[i], "success": bool(out.success[i])})

        record, policy = train_policy(episodes, algorithm, c.n_iterations, c.n_attempts, seed=seed,
                                      callback=evaluate_at)
    observer.close()
    key = pd.DataFrame([c.key])
    curves = key.merge(record[["iteration", "mean_reward", "std_reward", "policy_std", "kl"]],
                       how="cross")
    evaluation = key.merge(pd.DataFrame(rows), how="cross")
    return RunResult(c, curves, evaluation, time.perf_counter() - start, observer.renders)


def observation_needs(configs: list[RunConfig]) -> list[tuple[Batch, tuple[str, str]]]:
    """``(batch, (perception variant, profile))`` for every batch the runs observe."""
    return [(batch, (c.perception_variant, c.perception_profile))
            for c in configs for batch in batches(c)]


def regime_placement(regime: str, protocol: RobotTasksProtocol) -> str:
    """The object placement of a Table II regime (``paper``: the protocol's paper_placement)."""
    return protocol.paper_placement if regime == "paper" else "whole_region"


def plan(protocol: RobotTasksProtocol) -> list[RunConfig]:
    """The Table II runs: policy search x regime x task x seed x perception variant x world.

    The sim-to-robot row (``trained_in = sim``) uses the paper's perception and faithful TRPO
    only; the plus policy searches are trained on the robot.
    """
    p = protocol
    behaviors = {t: behavior_model(TASK_CLASSES[t].behaviour, p.profile) for t in p.tasks}
    cells = itertools.product(p.policy_searches, p.regimes, p.tasks, range(p.seeds),
                              p.perception_variants, p.trained_in)
    return [RunConfig(task, seed, variant, world, p.n_iterations, p.n_attempts, p.n_eval,
                      behaviors[task], p.profile, *trpo_knobs(p, search), p.init_std,
                      placement=regime_placement(regime, p), regime=regime,
                      policy_search=search)
            for search, regime, task, seed, variant, world in cells
            if world != "sim" or (variant == "paper" and search == "trpo")]


def trpo_knobs(protocol: RobotTasksProtocol, search: str) -> tuple[float, str]:
    """Faithful TRPO's ``(max_kl, baseline)`` for a run of ``search``: the protocol's for
    ``trpo``; the fields' defaults for a plus search, which does not use them (so an ablation
    of TRPO's knobs re-runs no plus run)."""
    if search == "trpo":
        return protocol.max_kl, protocol.baseline
    return RunConfig.max_kl, RunConfig.baseline


def efficiency_plan(protocol: RobotTasksProtocol) -> list[RunConfig]:
    """The data-efficiency runs: policy search x task x seed over the whole region, paper
    perception, trained on the robot, ``efficiency_budget_factor`` x the paper's iterations,
    the deterministic policy scored on ``efficiency_n_eval`` fresh scenes without distractors
    every ``efficiency_every`` iterations."""
    p = protocol
    n = p.n_iterations * p.efficiency_budget_factor
    checkpoints = tuple(range(p.efficiency_every, n, p.efficiency_every))
    return [RunConfig(task, seed, "paper", "robot", n, p.n_attempts, p.efficiency_n_eval,
                      behavior_model(TASK_CLASSES[task].behaviour, p.profile), p.profile,
                      *trpo_knobs(p, search), p.init_std, eval_iterations=checkpoints,
                      conditions=("none",), policy_search=search, part="efficiency")
            for search in p.policy_searches for task in p.tasks for seed in range(p.seeds)]


def table2(evaluation: pd.DataFrame) -> pd.DataFrame:
    """Table II: mean reward over attempts and seeds, std, t interval over seeds, paper value."""
    keys = ["regime", "task", "distractors", "perception_variant", "trained_in", "policy_search"]
    rows = []
    for group, frame in evaluation.groupby(keys, sort=False):
        per_seed = frame.groupby("seed")["reward"].mean().to_numpy()
        low, high = t_interval(per_seed)
        _, task, distractors, variant, world, search = group
        paper = (PAPER_TABLE2[task][DISTRACTOR_FAMILIES.index(distractors)]
                 if variant == "paper" and world == "robot" and search == "trpo"
                 and distractors in DISTRACTOR_FAMILIES else np.nan)
        rows.append({**dict(zip(keys, group, strict=True)), "mean_reward": frame.reward.mean(),
                     "std": frame.reward.std(ddof=0), "ci_low": low, "ci_high": high,
                     "success_rate": frame.success.mean(), "n_attempts": len(frame),
                     "n_seeds": frame.seed.nunique(), "paper": paper})
    return pd.DataFrame(rows)


def efficiency(evaluation: pd.DataFrame) -> pd.DataFrame:
    """Mean reward of μ(s) per (task, policy search, seed, attempts) of the efficiency runs."""
    keys = ["task", "policy_search", "seed", "attempts"]
    return (evaluation.groupby(keys, sort=False)
            .agg(mean_reward=("reward", "mean"), success_rate=("success", "mean"),
                 n_eval=("reward", "size")).reset_index())


def attempts_to_paper(curve: pd.DataFrame) -> pd.DataFrame:
    """Attempts each policy search needs to reach the paper's no-distractor Table II score.

    Per (task, policy search): the first evaluated budget at which the mean over seeds reaches
    ``PAPER_TABLE2[task][0]`` (1.13 grasping, 1.58 throwing), and per seed the first budget at
    which that seed does; NaN where it is not reached within the runs' budget (``max_attempts``).
    The scores at 180 attempts and at the largest budget come with their t 95 % interval over
    seeds (``*_ci_low``, ``*_ci_high``).
    """
    rows = []
    for (task, search), frame in curve.groupby(["task", "policy_search"], sort=False):
        target = PAPER_TABLE2[task][0]
        mean = frame.groupby("attempts")["mean_reward"].mean()
        at = {name: t_interval(frame[frame.attempts == budget].mean_reward.to_numpy())
              for name, budget in (("at_180", 180), ("final", mean.index.max()))}
        reached = mean.index[mean.to_numpy() >= target]
        per_seed = [frame[(frame.seed == s) & (frame.mean_reward >= target)].attempts.min()
                    for s in sorted(frame.seed.unique())]
        rows.append({"task": task, "policy_search": search, "paper": target,
                     "attempts_to_paper": reached.min() if len(reached) else np.nan,
                     "seeds_reaching": int(np.sum(np.isfinite(per_seed))),
                     "n_seeds": len(per_seed),
                     "median_seed_attempts": float(np.median(per_seed)) if per_seed else np.nan,
                     "best_mean_reward": mean.max(), "at_180": mean.get(180, np.nan),
                     "at_180_ci_low": at["at_180"][0], "at_180_ci_high": at["at_180"][1],
                     "final": mean.iloc[-1], "final_ci_low": at["final"][0],
                     "final_ci_high": at["final"][1], "max_attempts": mean.index.max()})
    return pd.DataFrame(rows)

