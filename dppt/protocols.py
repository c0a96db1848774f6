"""One frozen config per experiment protocol: every knob a researcher would ablate (docs/design.md
§9, *Protocols and profiles*).

``PROTOCOLS`` maps each stage (``behavior``, ``perception``, ``reaching``, ``robot_tasks``,
``regimes``, ``draws``, ``behavior_study``) to its frozen dataclass, whose defaults are the
paper's values (or the documented choices of ``docs/design.md``). A *profile*
(:data:`PROFILES`: ``paper``, ``quick``, ``tiny``) overrides sizes only, never code paths.

:func:`make_protocol` is the one way to build a protocol: the profile's sizes, then the caller's
knobs, each checked against the dataclass before any work; an unknown name, a wrong type, a
non-finite float, a negative number or a zero float (outside :data:`ZERO_ALLOWED`) is a
ValueError naming the knob. The paper profile with default knobs is the *reference* run
(:func:`is_reference`); :func:`protocol_hash` names any other. This module imports nothing
heavy, so the command line parses without torch or MuJoCo.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from dataclasses import dataclass, field
from typing import Any

from dppt.seeding import DRAW_SEED_STRIDE

#: names the protocols select from (the modules that implement them import these)
BEHAVIORS = ("grasp", "throw")
PERCEPTION_VARIANTS = ("paper", "robust")
#: the paper's four algorithms, and the data-efficient ones beyond it (the ``plus`` variant)
PAPER_ALGORITHMS = ("trpo", "vpg", "reps", "cem")
PLUS_ALGORITHMS = ("trpo_replay", "more")
REACHING_ALGORITHMS = PAPER_ALGORITHMS + PLUS_ALGORITHMS
REACHING_VARIANTS = ("faithful", "corrected", "sb3_contrib", "no_behavior", "plus")
#: the policy searches of Table II: faithful TRPO (the paper's) and the plus algorithms
POLICY_SEARCHES = ("trpo", *PLUS_ALGORITHMS)
REWARD_TYPES = ("continuous", "discrete")
ROBOT_TASKS = ("grasp", "throw")
TRAIN_WORLDS = ("robot", "sim")
ROBOT_PARTS = ("table2", "diagnosis", "efficiency")
BASELINES = ("linear", "none")
#: object placements (``dppt.sim.tasks.PLACEMENTS``): the task region's centre, a square of
#: ±3 cm or ±10 cm around it, or the whole region
PLACEMENTS = ("fixed", "pm3cm", "pm10cm", "whole_region")
#: Table II's placement regimes: today's whole region, and the paper's (``paper_placement``)
REGIMES = ("whole_region", "paper")
REGIME_PARTS = ("robot", "reaching")
PROFILE_NAMES = ("tiny", "quick", "paper")
#: numeric knobs that may be 0 (every other size, rate and scale must be > 0)
ZERO_ALLOWED = ("seed", "draw", "kl_weight", "kl_weights", "smoothness_weight", "reps_ridge",
                "reps_kl_penalty", "cem_extra_std")


def knob(default: Any, help: str, choices: tuple[str, ...] | None = None) -> Any:
    """A protocol field: its default, a one-line help text and (for names) the allowed values."""
    return field(default=default, metadata={"help": help, "choices": choices})


@dataclass(frozen=True)
class BehaviorProtocol:
    """Behaviour super-layer (paper Sec. III-B, IV-A): blind-controller data and trajectory VAEs."""

    profile: str = knob("paper", "the profile whose sizes are the defaults", PROFILE_NAMES)
    behaviors: tuple[str, ...] = knob(BEHAVIORS, "behaviour models to train", BEHAVIORS)
    n_trajectories: int = knob(10_000, "blind-controller trajectories per behaviour (paper: 10k)")
    epochs: int = knob(80, "VAE training epochs")
    latent_dim: int = knob(5, "latent (action) dimension (paper: 5)")
    kl_weight: float = knob(0.05, "weight of the KL term of the VAE loss")
    lr: float = knob(1e-3, "Adam learning rate (cosine decay to a tenth)")
    batch_size: int = knob(128, "VAE minibatch size")
    seed: int = knob(0, "dataset and training seed")
    draw: int = knob(0, "training draw: another initialisation and minibatch order on the same "
                     "dataset (0: the reference model; docs/design.md §11)")


@dataclass(frozen=True)
class PerceptionProtocol:
    """Perception super-layer (paper Sec. II-A, III-A): datasets, spatial autoencoders, read-out."""

    profile: str = knob("paper", "the profile whose sizes are the defaults", PROFILE_NAMES)
    variants: tuple[str, ...] = knob(PERCEPTION_VARIANTS, "training-set variants",
                                     PERCEPTION_VARIANTS)
    n_base: int = knob(50, "base images (paper: 50)")
    n_variants: int = knob(108, "displaced/distractor variants per base image (paper: 108)")
    epochs: int = knob(20, "spatial-autoencoder training epochs")
    initial_temperature: float = knob(0.05, "initial softmax temperature of the feature points")
    lr: float = knob(1e-3, "Adam learning rate")
    batch_size: int = knob(32, "training minibatch size")
    smoothness_weight: float = knob(0.01, "weight of the feature-point smoothness term")
    restart_above_cm: float = knob(10.0, "restart a training draw whose feature points missed "
                                   "the object after one epoch (median training-set read-out "
                                   "error above this, cm; 0: never)")
    n_fit: int = knob(150, "renders per task region to fit the linear read-out")
    n_eval: int = knob(100, "held-out renders per task region and distractor condition")
    seed: int = knob(0, "dataset, training and evaluation seed")
    draw: int = knob(0, "training draw: another initialisation and minibatch order on the same "
                     "dataset (0: the reference model; docs/design.md §11)")


@dataclass(frozen=True)
class ReachingProtocol:
    """Simulated reaching (paper Sec. IV-B): Fig. 6 and Table I."""

    profile: str = knob("paper", "the profile whose sizes (and models) are the defaults",
                        PROFILE_NAMES)
    algorithms: tuple[str, ...] = knob(REACHING_ALGORITHMS, "policy-search algorithms",
                                       REACHING_ALGORITHMS)
    variants: tuple[str, ...] = knob(REACHING_VARIANTS, "algorithm variants", REACHING_VARIANTS)
    reward_types: tuple[str, ...] = knob(REWARD_TYPES, "training rewards (Fig. 6's panels)",
                                         REWARD_TYPES)
    trials: int = knob(10, "independent trials (paper: 3; the first 3 are the paper's protocol)")
    n_iterations: int = knob(15, "policy-search iterations (paper: 15)")
    n_episodes: int = knob(25, "episodes per iteration (paper: 25)")
    n_targets: int = knob(25, "targets drawn per trial: the training targets, and as many "
                          "novel ones")
    training_targets: int = knob(25, "distinct training targets (the first k of the n_targets "
                                 "drawn; paper: unspecified, one per attempt)")
    seed: int = knob(0, "seed of the trials' targets and policies")
    ceiling_samples: int = knob(4000, "prior samples of the decoder-ceiling reference row")
    max_kl: float = knob(0.01, "TRPO's KL step size (rllab: 0.01)")
    baseline: str = knob("linear", "TRPO's and VPG's baseline (rllab: linear)", BASELINES)
    init_std: float = knob(1.0, "initial std of the Gaussian policy (rllab: 1)")
    vpg_learning_rate: float = knob(1e-3, "VPG's Adam learning rate (rllab: 1e-3)")
    reps_ridge: float = knob(1.0, "corrected REPS: ridge on the dual's v")
    reps_kl_penalty: float = knob(1.0, "corrected REPS: KL regularisation of the M-step")
    cem_min_elites: int = knob(10, "corrected CEM: minimum number of elites")
    cem_extra_std: float = knob(0.5, "corrected CEM: extra exploration std")


@dataclass(frozen=True)
class RobotTasksProtocol:
    """Grasping and ball throwing on the robot (paper Sec. IV-C): Fig. 7, Table II, diagnosis."""

    profile: str = knob("paper", "the profile whose sizes (and models) are the defaults",
                        PROFILE_NAMES)
    parts: tuple[str, ...] = knob(ROBOT_PARTS, "Table II runs, the layer diagnosis and/or the "
                                  "data-efficiency runs", ROBOT_PARTS)
    tasks: tuple[str, ...] = knob(ROBOT_TASKS, "tasks", ROBOT_TASKS)
    perception_variants: tuple[str, ...] = knob(PERCEPTION_VARIANTS, "perception variants",
                                                PERCEPTION_VARIANTS)
    trained_in: tuple[str, ...] = knob(TRAIN_WORLDS, "worlds the policy is trained in",
                                       TRAIN_WORLDS)
    regimes: tuple[str, ...] = knob(REGIMES, "object-placement regimes of Table II (the "
                                    "whole task region; the paper's, paper_placement)", REGIMES)
    paper_placement: str = knob("pm3cm", "the placement of the paper regime (docs/design.md "
                                "§8)", PLACEMENTS)
    policy_searches: tuple[str, ...] = knob(POLICY_SEARCHES, "policy searches of Table II "
                                            "(trpo: the paper's; the others: beyond it)",
                                            POLICY_SEARCHES)
    seeds: int = knob(10, "runs per configuration (paper: 1)")
    n_iterations: int = knob(15, "TRPO iterations (paper: 15)")
    n_attempts: int = knob(12, "attempts per iteration (paper: 12)")
    n_eval: int = knob(12, "deterministic attempts per distractor condition (paper: 12)")
    max_kl: float = knob(0.01, "TRPO's KL step size (rllab: 0.01)")
    baseline: str = knob("linear", "TRPO's baseline (rllab: linear)", BASELINES)
    init_std: float = knob(1.0, "initial std of the Gaussian policy (rllab: 1)")
    diagnosis_n_eval: int = knob(36, "diagnosis: fresh scenes each measurement is scored on")
    diagnosis_n_prior: int = knob(3000, "diagnosis: prior samples of the behaviour ceiling")
    diagnosis_budget_factor: int = knob(4, "diagnosis: the oracle's larger budget, x 15 iters")
    efficiency_budget_factor: int = knob(4, "data efficiency: the runs' budget, x 15 iterations "
                                         "(x 12 attempts: 720)")
    efficiency_every: int = knob(5, "data efficiency: evaluate every this many iterations")
    efficiency_n_eval: int = knob(36, "data efficiency: fresh scenes per evaluation")


@dataclass(frozen=True)
class RegimesProtocol:
    """The regime map: where the paper's claims hold (beyond the paper).

    The full network on the robot tasks over object placement x budget x TRPO step size, and
    Table I's TRPO over the number of distinct training targets x step size. The sizes of one
    run (attempts per iteration, episodes, targets) are those of the ``robot_tasks`` and
    ``reaching`` protocols of the same profile; budgets are multiples of the paper's 15
    iterations.
    """

    profile: str = knob("paper", "the profile whose sizes (and models) are the defaults",
                        PROFILE_NAMES)
    parts: tuple[str, ...] = knob(REGIME_PARTS, "the robot-task map and/or the reaching map",
                                  REGIME_PARTS)
    tasks: tuple[str, ...] = knob(ROBOT_TASKS, "robot tasks", ROBOT_TASKS)
    placements: tuple[str, ...] = knob(PLACEMENTS, "object placements", PLACEMENTS)
    budget_factors: tuple[int, ...] = knob((1, 2, 4), "budgets, in multiples of the paper's "
                                           "15 iterations (x 12 attempts: 180, 360, 720)")
    max_kls: tuple[float, ...] = knob((0.01, 0.05), "TRPO step sizes (rllab: 0.01)")
    seeds: int = knob(10, "robot runs per cell")
    n_eval: int = knob(36, "deterministic attempts per robot cell and budget (fresh scenes)")
    training_targets: tuple[int, ...] = knob((1, 5, 25), "reaching: distinct training targets")
    reaching_trials: int = knob(10, "reaching trials per cell")


@dataclass(frozen=True)
class DrawsProtocol:
    """The model-draw study: how much Table II moves with the draw of the trained layers.

    Independent training draws of the paper perception model and of both behaviour VAEs
    (``draw`` 0 is the reference model of each), their layer metrics, and Table II's headline
    runs (the paper perception, trained on the robot, scored without distractors and with them)
    repeated on each draw with the same seeds and scenes. The sizes of one run are the
    ``robot_tasks`` protocol's of the same profile (docs/design.md §11).
    """

    profile: str = knob("paper", "the profile whose sizes (and models) are the defaults",
                        PROFILE_NAMES)
    draws: int = knob(3, "training draws of every layer, the reference (draw 0) included")
    seeds: int = knob(10, "runs per cell and draw (the first are Table II's)")
    tasks: tuple[str, ...] = knob(ROBOT_TASKS, "robot tasks", ROBOT_TASKS)
    regimes: tuple[str, ...] = knob(REGIMES, "Table II's placement regimes", REGIMES)
    policy_searches: tuple[str, ...] = knob(("trpo", "trpo_replay"), "policy searches: faithful "
                                            "TRPO and the best plus search of Table II",
                                            POLICY_SEARCHES)


@dataclass(frozen=True)
class BehaviorStudyProtocol:
    """The behaviour-model study: which properties of ``g_b`` make policy search data-efficient
    (beyond the paper; docs/behavior-study.md).

    A family of grasp behaviour models on the behaviour stage's dataset: the trajectory VAE over
    latent size x KL weight, more training draws of the reference VAE, and the linear baseline
    (PCA). Each model's measures come from the model and the dataset alone; its outcome is
    Table I's reaching protocol in its latent space. The reaching factors vary the target
    region and the policy's initial std on the reference VAE. The sizes of one model and one
    trial are the ``behavior`` and ``reaching`` protocols' of the same profile.
    """

    profile: str = knob("paper", "the profile whose sizes (and models) are the defaults",
                        PROFILE_NAMES)
    latent_dims: tuple[int, ...] = knob((2, 3, 5, 8), "latent sizes of the VAE family")
    kl_weights: tuple[float, ...] = knob((0.02, 0.05, 0.125), "KL weights of the VAE family "
                                         "(today's 0.05, and a factor 2.5 either side)")
    draws: int = knob(3, "training draws of the reference VAE (latent 5, KL weight 0.05), the "
                      "reference included")
    linear_latent_dims: tuple[int, ...] = knob((5,), "latent sizes of the PCA baseline")
    policy_searches: tuple[str, ...] = knob(("trpo", "more"), "faithful TRPO and the best plus "
                                            "search of Table I (novel targets, continuous)",
                                            REACHING_ALGORITHMS)
    reward_types: tuple[str, ...] = knob(REWARD_TYPES, "training rewards", REWARD_TYPES)
    trials: int = knob(10, "reaching trials per model and cell (Table I's)")
    region_areas: tuple[float, ...] = knob((1.0, 0.5, 0.25), "reaching factors: the target "
                                           "region's area, a fraction of today's 24 x 44 cm")
    init_stds: tuple[float, ...] = knob((0.5, 1.0), "reaching factors: the policy's initial "
                                        "std (rllab: 1)")
    n_measure: int = knob(1000, "prior samples and dataset trajectories of the distribution "
                          "measures")
    k_nearest: int = knob(3, "k of the k-NN manifolds of precision and recall")
    n_anchors: int = knob(50, "prior points of the local-linearity fits")
    n_neighbours: int = knob(24, "latent neighbours per local-linearity fit")
    neighbourhood: float = knob(0.5, "radius of a local-linearity neighbourhood, in prior stds "
                                "(half rllab's initial policy std: where TRPO explores)")


PROTOCOLS: dict[str, type] = {"behavior": BehaviorProtocol, "perception": PerceptionProtocol,
                              "reaching": ReachingProtocol, "robot_tasks": RobotTasksProtocol,
                              "regimes": RegimesProtocol, "draws": DrawsProtocol,
                              "behavior_study": BehaviorStudyProtocol}


def training_seed(seed: int, draw: int) -> int:
    """The networks' seed of training draw ``draw`` of a protocol with ``seed``:
    ``seed + DRAW_SEED_STRIDE * draw`` (:mod:`dppt.seeding`)."""
    return seed + DRAW_SEED_STRIDE * draw

#: the one profile registry: per profile and stage, the sizes that differ from the paper's
PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {},
    "quick": {
        "behavior": {"n_trajectories": 3000, "epochs": 40},
        "perception": {"n_base": 20, "n_variants": 36, "epochs": 15, "n_fit": 60, "n_eval": 40},
        "reaching": {"trials": 3, "ceiling_samples": 2000},
        "robot_tasks": {"seeds": 1, "diagnosis_n_prior": 1000},
        "regimes": {"seeds": 1, "reaching_trials": 3},
        "draws": {"draws": 2, "seeds": 2},
        "behavior_study": {"latent_dims": (2, 5), "draws": 2, "trials": 3, "n_measure": 500,
                           "n_anchors": 20},
    },
    "tiny": {
        "behavior": {"n_trajectories": 400, "epochs": 4},
        "perception": {"n_base": 4, "n_variants": 4, "epochs": 2, "n_fit": 6, "n_eval": 3},
        "reaching": {"trials": 2, "n_iterations": 2, "n_episodes": 4, "n_targets": 4,
                     "training_targets": 4, "ceiling_samples": 50},
        "robot_tasks": {"seeds": 1, "n_iterations": 2, "n_attempts": 4, "n_eval": 3,
                        "diagnosis_n_eval": 4, "diagnosis_n_prior": 50,
                        "efficiency_budget_factor": 2, "efficiency_every": 1,
                        "efficiency_n_eval": 3},
        "regimes": {"seeds": 1, "n_eval": 3, "training_targets": (1, 2), "reaching_trials": 2},
        "draws": {"draws": 2, "seeds": 2},
        "behavior_study": {"latent_dims": (2, 5), "draws": 2, "trials": 2, "n_measure": 40,
                           "k_nearest": 2, "n_anchors": 3, "n_neighbours": 12},
    },
}


# ------------------------------------------------------------------------------- validation
def protocol_class(stage: Any) -> type:
    if stage not in PROTOCOLS:
        raise ValueError(f"stage must be one of {tuple(PROTOCOLS)}, got {stage!r}")
    return PROTOCOLS[stage]


def knob_types(cls: type) -> dict[str, Any]:
    """``{field: type}`` of a protocol (its resolved annotations)."""
    return typing.get_type_hints(cls)


def knob_names(stage: str) -> tuple[str, ...]:
    """The knobs of a stage's protocol, in declaration order (``profile`` first)."""
    return tuple(f.name for f in dataclasses.fields(protocol_class(stage)))


def type_name(annotation: Any) -> str:
    """``an int``, ``a float``, ``a list of str``: how an error message names a knob's type."""
    if typing.get_origin(annotation) is tuple:
        return f"a list of {typing.get_args(annotation)[0].__name__}"
    name = getattr(annotation, "__name__", str(annotation))
    return ("an " if name[0] in "aeiou" else "a ") + name


def _coerce(name: str, value: Any, annotation: Any, choices: tuple[str, ...] | None) -> Any:
    """``value`` as a field of type ``annotation`` (ValueError naming ``name`` if it is not)."""
    wrong = ValueError(f"{name} must be {type_name(annotation)}"
                       + (f" among {choices}" if choices else "") + f", got {value!r}")
    if typing.get_origin(annotation) is tuple:
        (item,) = typing.get_args(annotation)[:1]
        if isinstance(value, str):  # "a,b" from a notebook parameter or a config file
            value = [v.strip() for v in value.split(",") if v.strip()]
            if item in (int, float):
                try:
                    value = [item(v) for v in value]
                except ValueError:
                    raise wrong from None
        if not isinstance(value, list | tuple) or not value:
            raise wrong
        values = [_coerce(name, v, item, None) for v in value]
        if choices:
            bad = [v for v in values if v not in choices]
            if bad:
                raise ValueError(f"{name} must be among {choices}, got {bad}")
            return tuple(c for c in choices if c in values)  # canonical order, no repeats
        return tuple(values)
    if annotation is bool:
        if not isinstance(value, bool):
            raise wrong
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value!r}")
        return int(value)
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise wrong
        bound = ">= 0" if name in ZERO_ALLOWED else "> 0"
        if not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
        if value < 0:
            raise ValueError(f"{name} must be {bound}, got {value!r}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str) or (choices and value not in choices):
            raise wrong
        return value
    raise TypeError(f"unsupported knob type {annotation!r} of {name}")


def _is_numpy_integer(value: Any) -> bool:
    return type(value).__module__ == "numpy" and hasattr(value, "item")


def make_protocol(stage: str, profile: str = "paper", **knobs: Any) -> Any:
    """The protocol of ``stage`` at ``profile`` with ``knobs`` overriding its fields.

    A knob set to None means the profile's value. Unknown names and ill-typed values raise a
    ValueError naming the parameter and what is allowed, before any work.
    """
    cls = protocol_class(stage)
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {tuple(PROFILES)}, got {profile!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(knobs) - set(fields))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for the {stage} protocol: allowed "
                         f"{[n for n in fields if n != 'profile']}")
    if "profile" in knobs:
        raise ValueError("profile is chosen with the profile argument, not as a knob")
    hints = knob_types(cls)
    values: dict[str, Any] = {"profile": profile, **PROFILES[profile].get(stage, {})}
    for name, value in knobs.items():
        if value is None:
            continue
        if _is_numpy_integer(value):
            value = value.item()
        values[name] = _coerce(name, value, hints[name], fields[name].metadata.get("choices"))
    positive = [n for n, t in hints.items() if t in (int, float) and n not in ZERO_ALLOWED
                and not values.get(n, fields[n].default) > 0]
    positive += [n for n, t in hints.items() if typing.get_origin(t) is tuple
                 and typing.get_args(t)[0] in (int, float) and n not in ZERO_ALLOWED
                 and not all(v > 0 for v in values.get(n, fields[n].default))]
    if positive:
        raise ValueError(f"{positive[0]} must be > 0, got {values[positive[0]]!r}")
    return cls(**values)


def protocol_dict(protocol: Any) -> dict[str, Any]:
    """The protocol's fields as JSON-ready values (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(protocol).items()}


def protocol_hash(protocol: Any) -> str:
    """A short hash of a protocol's stage and fields (the name of its ``runs/`` folder)."""
    stage = next(s for s, c in PROTOCOLS.items() if isinstance(protocol, c))
    text = json.dumps([stage, protocol_dict(protocol)], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def is_reference(protocol: Any) -> bool:
    """Whether this is the paper profile with default knobs: the committed results' protocol."""
    return protocol == type(protocol)()


def changed_knobs(protocol: Any) -> dict[str, Any]:
    """The fields that differ from its profile's defaults: what an ablation changed."""
    stage = next(s for s, c in PROTOCOLS.items() if isinstance(protocol, c))
    reference = protocol_dict(make_protocol(stage, protocol.profile))
    return {k: v for k, v in protocol_dict(protocol).items() if reference[k] != v}


__all__ = [
    "BASELINES", "BEHAVIORS", "PERCEPTION_VARIANTS", "PLACEMENTS", "PROFILES", "PROTOCOLS",
    "PAPER_ALGORITHMS", "PLUS_ALGORITHMS", "POLICY_SEARCHES", "REACHING_ALGORITHMS",
    "REACHING_VARIANTS", "REGIMES", "REGIME_PARTS", "REWARD_TYPES",
    "ROBOT_PARTS", "ROBOT_TASKS", "TRAIN_WORLDS", "BehaviorProtocol", "BehaviorStudyProtocol",
    "DRAW_SEED_STRIDE",
    "DrawsProtocol", "PerceptionProtocol",
    "ReachingProtocol", "RegimesProtocol", "RobotTasksProtocol", "changed_knobs",
    "is_reference", "knob_names", "knob_types", "make_protocol", "protocol_class",
    "protocol_dict", "protocol_hash", "training_seed",
]
