"""The simulated reaching experiment: Fig. 5 and Table I of the paper (Sec. IV-B; docs/design.md
§8, *Reaching*).

The network is π'(s) followed by the frozen *grasp* decoder ``g_b``, without perception: the
state is the 2-D target mapped to [-1, 1]² over ``Reach.region`` (:func:`normalise`). Episodes
run in the ``sim`` world, rewards in decimetres (docs/design.md §4). One *trial* per
(algorithm, variant, reward type, trial) (:class:`TrialConfig`, :func:`plan`):
:func:`run_trial` trains π' by Algorithm 1 on the trial's training targets
(:func:`trial_targets`: 25 training and 25 novel targets, seeded by ``(seed, trial)`` alone, so
every algorithm and variant of trial k shares them and its initial policy) and scores the
deterministic policy μ(s) on both target sets with both rewards; it is a pure function of its
config. Variants (``faithful``, ``corrected``, ``sb3_contrib``, ``no_behavior``, ``plus``):
docs/design.md §8. :func:`references` gives the untrained policy and the decoder's ceiling.

Tables: :func:`table1` (each policy under the reward it was trained with, Student-t 95 %
intervals over trials, the paper's value beside the faithful rows); :func:`write_outputs` writes
``curves.csv``, ``evaluation.csv``, ``table1.csv``, ``table1.md``, ``references.csv``,
``targets.csv``, ``fig5.png``, ``fig5_extended.png`` and ``provenance.json``.
"""

from __future__ import annotations

import functools
import importlib.util
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dppt.algos import CORRECTED, make_algorithm, train_policy
from dppt.behavior.model import BehaviorModel, behavior_model, load_behavior
from dppt.behavior.vae import decode
from dppt.io import atomic_write, write_csv, write_json
from dppt.network import evaluate as evaluate_policy
from dppt.policy import GaussianMLPPolicy
from dppt.protocols import (
    PAPER_ALGORITHMS,
    PLUS_ALGORITHMS,
    REACHING_ALGORITHMS,
    REACHING_VARIANTS,
    ReachingProtocol,
)
from dppt.seeding import REACH_REFERENCES_STREAM, REACH_TARGETS_STREAM
from dppt.sim import arm
from dppt.sim.tasks import make_task
from dppt.sim.tasks.base import TABLE_Z, Outcome, Scene, Task
from dppt.sim.tasks.reach import REWARD_TYPES, Reach, discretise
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
NOVEL_MIN_DISTANCE = 0.01  #: m; novel targets keep this far from every training target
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


# ------------------------------------------------------------------------------ targets, states
def trial_seed(seed: int, trial: int) -> int:
    """The seed of trial ``trial`` (policy init, episode order, action noise, algorithm RNG)."""
    return int(np.random.SeedSequence([int(seed), int(trial)]).generate_state(1)[0])


def trial_targets(seed: int, trial: int, n_targets: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """The trial's training and novel targets ``[n, 3]`` (m, on the table), disjoint."""
    rng = np.random.default_rng([int(seed), int(trial), REACH_TARGETS_STREAM])
    x0, x1, y0, y1 = Reach.region

    def draw() -> np.ndarray:
        return np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), TABLE_Z])

    training = np.stack([draw() for _ in range(n_targets)])
    novel: list[np.ndarray] = []
    while len(novel) < n_targets:
        p = draw()
        if np.min(np.linalg.norm(training[:, :2] - p[:2], axis=1)) >= NOVEL_MIN_DISTANCE:
            novel.append(p)
    return training, np.stack(novel)


def normalise(targets: np.ndarray) -> np.ndarray:
    """Table (x, y) of targets ``[n, >=2]`` → states in [-1, 1]² over ``Reach.region``."""
    x0, x1, y0, y1 = Reach.region
    lo, hi = np.array([x0, y0]), np.array([x1, y1])
    return 2.0 * (np.asarray(targets, dtype=np.float64)[:, :2] - lo) / (hi - lo) - 1.0


# ------------------------------------------------------------------------------------- episodes
class ReachEpisodes:
    """Reaching as a batched :class:`dppt.algos.train.Episodes` source over fixed targets.

    ``reset(n, rng)`` picks ``n`` targets: consecutive random permutations of all of them (with
    n = number of targets: each target once); ``step(actions)`` maps the actions to trajectories
    (``to_trajectory``: g_b, or the scaled identity of the ablation), executes them in one batch
    and returns the ``reward_type`` reward. Every step is logged for the learning curves.
    """

    state_dim = 2

    def __init__(self, task: Task, targets: np.ndarray, reward_type: str,
                 to_trajectory: Callable[[np.ndarray], np.ndarray]) -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
        self.task, self.reward_type, self.to_trajectory = task, reward_type, to_trajectory
        self.targets = np.asarray(targets, dtype=np.float64)
        self.states = normalise(self.targets)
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


# --------------------------------------------------------------------------------------- trials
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
    Returns the trial's Fig. 5 curves and Table I evaluation rows (:class:`TrialResult`).
    """
    start = time.perf_counter()
    c = config
    seed = trial_seed(c.seed, c.trial)
    training, novel = trial_targets(c.seed, c.trial, c.n_targets)
    training = training[:c.training_targets]  # the first k: the same novel set for every k
    to_trajectory = trajectory_map(c)
    episodes = ReachEpisodes(_task(), training, c.reward_type, to_trajectory)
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
                                                     to_trajectory))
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


def table1_markdown(table: pd.DataFrame, refs: pd.DataFrame | None = None) -> str:
    """Table I in the paper's layout (rows: algorithm/variant; columns: targets x reward).

    ``refs`` (from :func:`references`) adds the reference rows, mean over trials.
    """
    main = table[table.eval_reward == table.reward_type]
    columns = [(t, r) for t in TARGET_SETS for r in REWARD_TYPES]
    lines = ["| algorithm | variant | " + " | ".join(f"{t} {r}" for t, r in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for (algorithm, variant), frame in main.groupby(["algorithm", "variant"], sort=False):
        cells = []
        for t, r in columns:
            hit = frame[(frame.targets == t) & (frame.reward_type == r)]
            cells.append("" if hit.empty else
                         "{:.2f} [{:.2f}, {:.2f}]".format(*hit.iloc[0][
                             ["mean_reward", "ci_low", "ci_high"]]))
        lines.append(f"| {algorithm} | {variant} | " + " | ".join(cells) + " |")
        if variant == "faithful" and algorithm in PAPER_TABLE1:
            paper = [f"{paper_value(algorithm, t, r):.2f}" for t, r in columns]
            lines.append(f"| {algorithm} | paper | " + " | ".join(paper) + " |")
    if refs is not None and len(refs):
        means = refs.groupby(["reference", "targets", "eval_reward"]).mean_reward.mean()
        for reference in ("initial_policy", "decoder_ceiling"):
            cells = [f"{means[reference, t, r]:.2f}" for t, r in columns]
            lines.append(f"| (reference) | {reference} | " + " | ".join(cells) + " |")
    n = sorted(main.n_trials.unique().tolist())
    return ("Table I: deterministic policy (mean action) after training, mean reward over "
            f"targets, mean over {n} trials [t 95 % interval]; each policy scored with "
            "the reward it was trained with. References: initial_policy = g_b(0) on every "
            "target (the untrained mean); decoder_ceiling = best of the prior samples per "
            "target (behaviour coverage).\n\n" + "\n".join(lines) + "\n")


STYLES = {"faithful": "-", "corrected": "--", "sb3_contrib": ":", "no_behavior": "-.",
          "plus": "-"}
COLOURS = {"trpo": "tab:blue", "vpg": "tab:green", "reps": "tab:orange", "cem": "tab:red",
           "trpo_replay": "tab:purple", "more": "tab:brown"}


def fig5(curves: pd.DataFrame, path: str | Path, variants: Sequence[str] = VARIANTS) -> Path:
    """Fig. 5: mean reward of the stochastic episodes per iteration, mean ± 95 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = curves[curves.variant.isin(variants)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    for ax, reward_type in zip(axes, REWARD_TYPES, strict=True):
        panel = data[data.reward_type == reward_type]
        for (algorithm, variant), frame in ordered(panel, ["algorithm", "variant"]).groupby(
                ["algorithm", "variant"], sort=False):
            pivot = frame.pivot(index="iteration", columns="trial", values="mean_reward")
            mean = pivot.mean(axis=1)
            band = np.array([t_interval(row) for row in pivot.to_numpy()])
            x = pivot.index.to_numpy() + 1
            label = algorithm.upper() + ("" if variant == "faithful" else f" ({variant})")
            ax.plot(x, mean, STYLES[variant], color=COLOURS[algorithm], label=label)
            ax.fill_between(x, band[:, 0], band[:, 1], color=COLOURS[algorithm], alpha=0.12)
        n_trials, n_episodes = panel.trial.nunique(), panel.episodes.min()
        ax.set(title=f"{reward_type} reward ({n_trials} trials, mean ± t 95 %)",
               xlabel=f"iteration ({n_episodes} episodes each)", ylabel="average reward")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), frameon=False)
    rows = -(-len(labels) // 4)  # legend rows under the axes, each about 6 % of the height
    fig.tight_layout(rect=(0, 0.06 * rows, 1, 1))
    path = Path(path)
    atomic_write(path, lambda p: fig.savefig(p, dpi=120))
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------- protocol
def peers_missing() -> str | None:
    """Why the ``sb3_contrib`` peer cannot run here, or None if it can."""
    missing = [m for m in ("sb3_contrib", "stable_baselines3", "gymnasium")
               if importlib.util.find_spec(m) is None]
    if missing:
        return (f"{', '.join(missing)} not installed (optional extra: pip install -e "
                "'.[peers]')")
    return None


def write_outputs(out: str | Path, result: dict[str, Any], provenance: bool = True
                  ) -> list[Path]:
    """Write the CSVs, Table I markdown, figures and (``provenance``) the provenance, last
    (each atomically). The stage runner writes the provenance itself, with the files' digests
    (:func:`dppt.reproduce.stages.write_provenance`)."""
    out = Path(out)
    paths = [write_csv(out / "curves.csv", result["curves"]),
             write_csv(out / "evaluation.csv", result["evaluation"]),
             write_csv(out / "table1.csv", result["table1"]),
             write_csv(out / "references.csv", result["references"]),
             write_csv(out / "targets.csv", result["targets"])]
    text = table1_markdown(result["table1"], result["references"])
    paths.append(atomic_write(out / "table1.md", lambda p: p.write_text(text)))
    variants = set(result["curves"].variant)
    if "faithful" in variants:  # the paper's figure
        paths.append(fig5(result["curves"], out / "fig5.png", ("faithful",)))
    if variants != {"faithful"}:
        paths.append(fig5(result["curves"], out / "fig5_extended.png", VARIANTS))
    if provenance:
        paths.append(write_json(out / "provenance.json", result["provenance"]))
    return paths
