"""The simulated reaching experiment: Fig. 6 and Table I of the paper (Sec. IV-B; docs/design.md
§8, *Reaching*).

The network is π'(s) followed by the frozen *grasp* decoder ``g_b``, without perception: the
state is the 2-D target mapped to [-1, 1]² over ``Reach.region``. Episodes
(:mod:`dppt.experiments.reach_episodes`) run in the ``sim`` world, rewards in decimetres
(docs/design.md §4). One *trial* per
(algorithm, variant, reward type, trial) (:class:`TrialConfig`, :func:`plan`): :func:`run_trial`,
a pure function of its config, trains π' by Algorithm 1 on the trial's training targets
(25 training and 25 novel targets seeded by ``(seed, trial)`` alone, so every algorithm and
variant of trial k shares them and its initial policy) and scores μ(s) on
both target sets with both rewards. Variants: docs/design.md §8. :func:`references`: the
untrained policy and the decoder's ceiling. :func:`table1`: each policy under the reward it was
trained with, t 95 % intervals over trials, the paper's value beside the faithful rows. The
stage (:class:`dppt.reproduce.stages.ReachingStage`) writes them with the paper's Fig. 6
(:mod:`dppt.experiments.figures`).
"""

from __future__ import annotations

import functools
import importlib.util
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from dppt.algos import CORRECTED, make_algorithm, train_policy
from dppt.behavior.model import BehaviorModel, behavior_model, load_behavior
from dppt.behavior.vae import decode
from dppt.experiments.reach_episodes import (
    ReachEpisodes,
    evaluate,
    target_region,
    trial_targets,
)
from dppt.policy import GaussianMLPPolicy
from dppt.protocols import (
    PAPER_ALGORITHMS,
    PLUS_ALGORITHMS,
    REACHING_ALGORITHMS,
    REACHING_VARIANTS,
    ReachingProtocol,
)
from dppt.seeding import REACH_REFERENCES_STREAM
from dppt.sim import arm
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import TABLE_Z, Scene, Task
from dppt.sim.tasks.reach import REWARD_TYPES, discretise
from dppt.stats import t_interval
from dppt.threads import torch_threads

ALGORITHMS = REACHING_ALGORITHMS
VARIANTS = REACHING_VARIANTS
#: the algorithms each variant exists for
VARIANT_ALGORITHMS: dict[str, tuple[str, ...]] = {
    "faithful": PAPER_ALGORITHMS,
    "corrected": tuple(a for a in PAPER_ALGORITHMS if a in CORRECTED),
    "sb3_contrib": ("trpo",),
    "no_behavior": ("trpo",),
    "plus": PLUS_ALGORITHMS,
}
TARGET_SETS = ("training", "novel")
#: paper Table I (design.md §8): (training continuous, training discrete, novel cont., novel disc.)
PAPER_TABLE1: dict[str, tuple[float, float, float, float]] = {
    "trpo": (0.57, 0.50, 0.55, 0.50),
    "reps": (0.01, 0.00, -0.01, 0.00),
    "vpg": (0.03, 0.04, 0.02, 0.02),
    "cem": (-1.12, -0.24, -1.3, -0.26),
}


def paper_value(algorithm: str, targets: str, reward_type: str) -> float:
    """The paper's Table I entry (NaN for algorithms the paper did not run)."""
    if algorithm not in PAPER_TABLE1:
        return float("nan")
    column = 2 * TARGET_SETS.index(targets) + REWARD_TYPES.index(reward_type)
    return PAPER_TABLE1[algorithm][column]


# --------------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class TrialConfig:
    """Everything one trial depends on; :func:`run_trial` is a pure function of it.

    ``algo_kwargs`` are the keyword arguments the algorithm is built with (only the knobs of
    the protocol that reach this algorithm and variant, so an ablation of one algorithm's knob
    re-runs that algorithm's trials only).
    """

    algorithm: str
    variant: str
    reward_type: str
    trial: int
    seed: int = 0
    n_iterations: int = 15
    n_episodes: int = 25
    n_targets: int = 25
    behavior: BehaviorModel = field(default_factory=lambda: behavior_model("grasp"))
    init_std: float = 1.0
    algo_kwargs: tuple[tuple[str, Any], ...] = ()
    training_targets: int | None = None  #: distinct training targets (None: all n_targets)
    #: the target region's area, a fraction of ``Reach.region``'s (same centre and shape)
    region_area: float = 1.0

    @property
    def key(self) -> dict[str, Any]:
        return {"algorithm": self.algorithm, "variant": self.variant,
                "reward_type": self.reward_type, "trial": self.trial}


def algorithm_kwargs(protocol: ReachingProtocol, algorithm: str, variant: str
                     ) -> tuple[tuple[str, Any], ...]:
    """The keyword arguments of ``make_algorithm`` for one (algorithm, variant) of a protocol.

    Faithful: rllab's defaults, with the protocol's TRPO step size and TRPO/VPG baseline and
    learning rate; corrected: the corrected variants' terms (``dppt.algos.CORRECTED``, whose
    numbers are knobs of the protocol).
    """
    p = protocol
    kwargs: dict[str, Any] = {}
    if algorithm == "trpo":
        kwargs = {"max_kl": p.max_kl, "baseline": p.baseline}
    elif algorithm == "vpg":
        kwargs = {"learning_rate": p.vpg_learning_rate, "baseline": p.baseline}
    if variant == "corrected":
        kwargs.update(CORRECTED[algorithm])
        if algorithm == "reps":
            kwargs.update(ridge=p.reps_ridge, kl_penalty=p.reps_kl_penalty)
        if algorithm == "cem":
            kwargs.update(min_elites=p.cem_min_elites, extra_std=p.cem_extra_std)
    return tuple(sorted(kwargs.items()))


def plan(protocol: ReachingProtocol) -> list[TrialConfig]:
    """The trials of a protocol: every (algorithm, variant) pair that exists x reward x trial.

    Variants only exist for some algorithms (``VARIANT_ALGORITHMS``); pairs that do not exist
    are left out (a ValueError when none is left).
    """
    p = protocol
    pairs = [(a, v) for v in p.variants for a in p.algorithms if a in VARIANT_ALGORITHMS[v]]
    if not pairs:
        raise ValueError(f"no (algorithm, variant) pair to run for algorithms={p.algorithms} "
                         f"and variants={p.variants}: variants exist for {VARIANT_ALGORITHMS}")
    if not 1 <= p.training_targets <= p.n_targets:
        raise ValueError(f"training_targets must be between 1 and n_targets ({p.n_targets}), "
                         f"got {p.training_targets}")
    behavior = behavior_model("grasp", p.profile)
    k = None if p.training_targets == p.n_targets else p.training_targets
    return [TrialConfig(a, v, r, trial, p.seed, p.n_iterations, p.n_episodes, p.n_targets,
                        behavior, p.init_std, algorithm_kwargs(p, a, v), training_targets=k)
            for a, v in pairs for r in p.reward_types for trial in range(p.trials)]


# --------------------------------------------------------------------------------------- trials
def trial_seed(seed: int, trial: int) -> int:
    """The seed of trial ``trial`` (policy init, episode order, action noise, algorithm RNG)."""
    return int(np.random.SeedSequence([int(seed), int(trial)]).generate_state(1)[0])


@functools.cache
def _task() -> Task:
    """One reach task per process (model compile + rollout thread pool)."""
    return make_task("reach", "sim")


@functools.cache
def _behavior(spec: BehaviorModel) -> tuple[Any, str]:
    """The frozen grasp VAE of ``spec`` and its checkpoint key, once per process."""
    model, info = load_behavior(spec, progress=False)
    return model, info["key"]


def trajectory_map(config: TrialConfig) -> Callable[[np.ndarray], np.ndarray]:
    """Actions → trajectories ``[B, 20, 7]``: g_b, or the scaled identity (``no_behavior``)."""
    vae, _ = _behavior(config.behavior)
    if config.variant == "no_behavior":
        scale = vae.scale.double().numpy()
        return lambda a: np.asarray(a).reshape(-1, arm.T, arm.N_JOINTS) * scale
    return lambda a: decode(vae, a)


@dataclass
class TrialResult:
    config: TrialConfig
    curves: pd.DataFrame  #: one row per iteration
    evaluation: pd.DataFrame  #: one row per target set x eval reward
    seconds: float


def run_trial(config: TrialConfig) -> TrialResult:
    """Train one policy (Algorithm 1) and evaluate its deterministic version (Table I).

    A pure function of ``config``: torch runs on one thread (the policy networks are tiny, and
    float sums then do not depend on the thread count); MuJoCo stays batched and multi-threaded.
    Returns the trial's Fig. 6 curves and Table I evaluation rows (:class:`TrialResult`).
    """
    start = time.perf_counter()
    c = config
    seed = trial_seed(c.seed, c.trial)
    region = target_region(c.region_area)
    training, novel = trial_targets(c.seed, c.trial, c.n_targets, region)
    training = training[:c.training_targets]  # the first k: the same novel set for every k
    to_trajectory = trajectory_map(c)
    episodes = ReachEpisodes(_task(), training, c.reward_type, to_trajectory, region)
    with torch_threads(1):
        if c.variant == "sb3_contrib":
            from dppt.experiments.peers import train_sb3_trpo

            act = train_sb3_trpo(episodes, c.n_iterations, c.n_episodes, seed)
            policy_std = np.full(c.n_iterations, np.nan)
        else:
            action_dim = (arm.T * arm.N_JOINTS if c.variant == "no_behavior"
                          else c.behavior.vae.latent_dim)
            policy = GaussianMLPPolicy(2, action_dim, init_std=c.init_std, seed=seed)
            kwargs = dict(c.algo_kwargs)
            if c.algorithm == "reps":
                kwargs["seed"] = seed  # rllab draws v₀ from the run's RNG
            algorithm = make_algorithm(c.algorithm, policy, **kwargs)
            record, policy = train_policy(episodes, algorithm, c.n_iterations, c.n_episodes,
                                          seed=seed)
            act, policy_std = policy.mean_action, record["policy_std"].to_numpy()
        curves = episodes.curves(c.n_episodes).assign(policy_std=policy_std)
        evaluations = []
        for name, targets in zip(TARGET_SETS, (training, novel), strict=True):
            per_target = evaluate(act, ReachEpisodes(_task(), targets, c.reward_type,
                                                     to_trajectory, region))
            for eval_reward in REWARD_TYPES:
                evaluations.append({
                    "targets": name, "eval_reward": eval_reward,
                    "mean_reward": per_target[eval_reward].mean(),
                    "mean_distance_cm": per_target["distance_cm"].mean(),
                    "within_2cm": (per_target["distance_cm"] < 2.0).mean(),
                    "velocity_clipped": per_target["velocity_clipped"].iloc[0],
                    "position_clipped": per_target["position_clipped"].iloc[0]})
    key = pd.DataFrame([c.key])
    curves = key.merge(curves, how="cross")
    evaluation = key.merge(pd.DataFrame(evaluations), how="cross")
    return TrialResult(c, curves, evaluation, time.perf_counter() - start)


def references(seed: int, trials: int, n_targets: int, behavior: BehaviorModel,
               n_samples: int) -> pd.DataFrame:
    """Two reference scores per trial and target set, to read Table I against (not policies).

    - ``initial_policy``: the deterministic initial policy, μ(s) = 0 for every s (the output
      layer is zero-initialised), i.e. ``g_b(0)`` on every target: where a policy search that
      does not move its mean stays (paper Table I: VPG, REPS ≈ 0).
    - ``decoder_ceiling``: the best of ``n_samples`` prior samples ``a ~ N(0, I)`` per target,
      an estimate from below of the best reward reachable through ``g_b``: behaviour coverage.
    """
    config = TrialConfig("trpo", "faithful", "continuous", 0, seed, n_targets=n_targets,
                         behavior=behavior)
    to_trajectory, task = trajectory_map(config), _task()
    rng = np.random.default_rng([seed, REACH_REFERENCES_STREAM])
    with torch_threads(1):
        latent = rng.standard_normal((n_samples, behavior.vae.latent_dim))
        prior = task.execute(to_trajectory(latent),
                             Scene(0, np.array([0.5, 0.2, TABLE_Z]))).tool_final[:, :2]
        rows = []
        for trial in range(trials):
            for name, targets in zip(TARGET_SETS, trial_targets(seed, trial, n_targets),
                                     strict=True):
                episodes = ReachEpisodes(task, targets, "continuous", to_trajectory)
                initial = evaluate(lambda s: np.zeros((len(s), 5)), episodes)
                gaps = np.linalg.norm(prior[None] - targets[:, None, :2], axis=-1).min(axis=1)
                best = {"continuous": task.distance_reward(gaps)}
                best["discrete"] = discretise(best["continuous"])
                for eval_reward in REWARD_TYPES:
                    rows.append({"reference": "initial_policy", "trial": trial, "targets": name,
                                 "eval_reward": eval_reward,
                                 "mean_reward": initial[eval_reward].mean(),
                                 "mean_distance_cm": initial["distance_cm"].mean()})
                    rows.append({"reference": "decoder_ceiling", "trial": trial,
                                 "targets": name, "eval_reward": eval_reward,
                                 "mean_reward": best[eval_reward].mean(),
                                 "mean_distance_cm": 100 * gaps.mean()})
    return ordered(pd.DataFrame.from_records(rows),
                    ["reference", "trial", "targets", "eval_reward"])


@dataclass(frozen=True)
class ReferencesConfig:
    """The reference rows of Table I (untrained policy, decoder ceiling): one more trial."""

    seed: int
    trials: int
    n_targets: int
    behavior: BehaviorModel
    n_samples: int


def run_references(config: ReferencesConfig) -> pd.DataFrame:
    """:func:`references` of a reaching run, as a trial (a pure function of its config)."""
    return references(config.seed, config.trials, config.n_targets, config.behavior,
                      config.n_samples)


def targets_frame(seed: int, trials: int, n_targets: int) -> pd.DataFrame:
    """Every trial's training and novel targets (table x, y in m), tidy."""
    rows = [{"trial": trial, "targets": name, "index": i, "x": p[0], "y": p[1]}
            for trial in range(trials)
            for name, targets in zip(TARGET_SETS, trial_targets(seed, trial, n_targets),
                                     strict=True)
            for i, p in enumerate(targets)]
    return pd.DataFrame.from_records(rows)


# ------------------------------------------------------------------------------------ summaries
def ordered(frame: pd.DataFrame, columns: Sequence[str]) -> pd.DataFrame:
    """Stable sort by ``columns``, named columns in their canonical order (not alphabetical)."""
    orders = {"algorithm": ALGORITHMS, "variant": VARIANTS, "reward_type": REWARD_TYPES,
              "targets": TARGET_SETS, "eval_reward": REWARD_TYPES}
    keys = [c for c in columns if c in frame]

    def sort_key(col: pd.Series) -> pd.Series:
        return col.map({v: i for i, v in enumerate(orders[col.name])}) if col.name in orders \
            else col

    return frame.sort_values(keys, key=sort_key, kind="stable").reset_index(drop=True)


def table1(evaluation: pd.DataFrame) -> pd.DataFrame:
    """Table I: mean over trials with a t 95 % interval, beside the paper's value."""
    keys = ["algorithm", "variant", "reward_type", "targets", "eval_reward"]
    rows = []
    for group, frame in evaluation.groupby(keys, sort=False):
        values = frame.sort_values("trial")["mean_reward"].to_numpy()
        low, high = t_interval(values)
        row = dict(zip(keys, group, strict=True))
        algorithm, variant, reward_type, targets, eval_reward = group
        paper = (paper_value(algorithm, targets, reward_type)
                 if variant == "faithful" and eval_reward == reward_type else float("nan"))
        rows.append({**row, "mean_reward": values.mean(), "ci_low": low, "ci_high": high,
                     "n_trials": len(values), "paper": paper,
                     "mean_distance_cm": frame["mean_distance_cm"].mean()})
    return ordered(pd.DataFrame.from_records(rows), keys)


# ------------------------------------------------------------------------------------- protocol
def peers_missing() -> str | None:
    """Why the ``sb3_contrib`` peer cannot run here, or None if it can."""
    missing = [m for m in ("sb3_contrib", "stable_baselines3", "gymnasium")
               if importlib.util.find_spec(m) is None]
    if missing:
        return (f"{', '.join(missing)} not installed (optional extra: pip install -e "
                "'.[peers]')")
    return None

