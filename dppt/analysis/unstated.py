"""The setup choices the paper leaves unstated, named once (docs/unstated.md).

Every choice that the paper (Ghadirzadeh et al., IROS 2017) does not state and that can move a
number of Tables I or II is one :class:`UnstatedChoice` in :data:`REGISTRY`: the paper's sentence
that leaves it open, the knob that sets it today, the plausible range with the argument for its
ends, and where dppt already varies it. Today's value is never written here: it is read from the
knob (:meth:`UnstatedChoice.today`), so the registry cannot disagree with the code.

A knob is a dotted path of one of two kinds:

* ``"ReachingProtocol.n_targets"``: a protocol knob (:data:`dppt.protocols.PROTOCOLS`), set by a
  CLI flag or a notebook parameter; today's value is the paper profile's.
* ``"dppt.sim.tasks.throw.CLOSE_RADIUS"``: a constant, class attribute or function of the code,
  resolved by import; changing it is a code change, which the cache sees (docs/design.md §9).

:func:`unstated_table` is the table of docs/unstated.md (the generated block ``unstated``).
"""

from __future__ import annotations

import colorsys
import importlib
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import mujoco
import numpy as np
import pandas as pd

from dppt.protocols import PROTOCOLS, make_protocol
from dppt.sim.tasks.base import DISTANCE_UNIT
from dppt.sim.worlds import WorldConfig, load_model

#: protocol class name -> its stage (``"ReachingProtocol"`` -> ``"reaching"``)
_STAGES = {cls.__name__: stage for stage, cls in PROTOCOLS.items()}


def resolve(knob: str) -> Any:
    """The object a knob names: a protocol knob's paper-profile value, or the code object.

    Raises LookupError when the path names nothing (a renamed knob fails loudly)."""
    head, _, rest = knob.partition(".")
    if head in _STAGES:
        names = {f.name for f in fields(PROTOCOLS[_STAGES[head]])}
        if rest not in names:
            raise LookupError(f"{knob}: {head} has no knob {rest!r}")
        return getattr(make_protocol(_STAGES[head], "paper"), rest)
    parts = knob.split(".")
    for i in range(len(parts) - 1, 0, -1):  # the longest importable module prefix
        try:
            obj: Any = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                raise LookupError(f"{knob}: {'.'.join(parts[:i])} has no {name!r} on the path")
            obj = getattr(obj, name)
        return obj
    raise LookupError(f"{knob}: no module on the path")


def is_protocol_knob(knob: str) -> bool:
    """Whether the knob is a protocol's (a flag and a notebook parameter) or the code's."""
    return knob.partition(".")[0] in _STAGES


def bin_edges(discretise: Callable[[np.ndarray], np.ndarray]) -> tuple[float, ...]:
    """The continuous rewards at which a discretisation changes level, highest first (found
    on a 0.0005 grid over [−3, 1], to three decimals)."""
    r = np.round(np.arange(1.0, -3.0, -0.0005), 4)
    level = discretise(r)
    return tuple(round(float(r[i] + r[i + 1]) / 2, 3) + 0.0
                 for i in np.flatnonzero(level[1:] != level[:-1]))


def reward_exponent(distance_reward: Callable[[np.ndarray], np.ndarray]) -> float:
    """The exponent ``k`` of a reward ``1 − (d / unit)^k``, from its values at two distances."""
    d = np.array([0.01, 0.04])
    miss = 1.0 - distance_reward(d)
    return float(np.log(miss[1] / miss[0]) / np.log(d[1] / d[0]))


def _region(region: tuple[float, float, float, float]) -> str:
    x0, x1, y0, y1 = region
    return (f"x ∈ [{x0:.2f}, {x1:.2f}] m × y ∈ [{y0:.2f}, {y1:.2f}] m "
            f"({(x1 - x0) * 100:.0f} × {(y1 - y0) * 100:.0f} cm)")


def _hue(rgb: np.ndarray) -> float:
    return colorsys.rgb_to_hsv(*(float(c) for c in rgb[:3]))[0] * 360.0


def _distractors(families: tuple[str, ...]) -> str:
    """The unknown family's bodies in the scene asset, each with its hue's distance from the
    target's (degrees; the benchmark's ``object_hue`` family lies within 15°)."""
    model = load_model(WorldConfig("sim"))
    target = _hue(model.mat("pikachu").rgba)
    if "unknown" not in families:
        return "no unknown family"
    bodies = [f"unknown_{i}" for i in range(model.nbody) if _has_body(model, f"unknown_{i}")]
    shown = []
    for name in bodies:
        first = int(model.body(name).geomadr[0])
        shape = mujoco.mjtGeom(int(model.geom_type[first])).name.split("_")[-1].lower()
        off = abs((_hue(model.geom_rgba[first]) - target + 180.0) % 360.0 - 180.0)
        shown.append(f"{shape} {off:.0f}°")
    return f"{len(bodies)} bodies, hue from the target's: " + ", ".join(shown)


def _has_body(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0


@dataclass(frozen=True)
class UnstatedChoice:
    """One setup choice the paper leaves open (docs/unstated.md)."""

    name: str  #: short identifier
    choice: str  #: what is left open, in a few words
    paper: str  #: the paper's sentence that leaves it open, with its section
    knob: str  #: the dotted path that sets it (:func:`resolve`)
    plausible: str  #: the plausible range, its two ends
    argument: str  #: why the range ends where it does
    moves: str  #: the results it can move
    varied: str = ""  #: where dppt already varies it (a stage's axis), if anywhere
    view: Callable[[Any], str] = repr  #: today's value, as shown, from the knob's object

    def today(self) -> str:
        """Today's value, read from the knob."""
        return self.view(resolve(self.knob))


REGISTRY: tuple[UnstatedChoice, ...] = (
    UnstatedChoice(
        "distance_unit", "the reward's distance unit",
        "“the continuous reward is calculated as r = 1 − ‖p − p*‖^(1/2)” (Sec. IV-B); no unit",
        "dppt.sim.tasks.base.DISTANCE_UNIT", "0.05 m to 0.2 m",
        "Metres are impossible (CEM's −1.12 would be a 4.5 m miss) and centimetres implausible "
        "(TRPO's 0.57 would be a 1.8 mm miss). At 0.05 m CEM's −1.12 is a 22 cm miss, at 0.2 m "
        "a 90 cm one, twice the target region's diagonal.",
        "Table I (every cell); grasping's continuous reward in Table II",
        view=lambda unit: f"{unit} m (decimetres)"),
    UnstatedChoice(
        "reward_exponent", "the exponent of the distance in the reward",
        "“r = 1 − ‖p − p*‖^(1/2)” (Sec. IV-B)",
        "dppt.sim.tasks.base.Task.distance_reward", "0.5 to 1",
        "0.5 is the formula as printed; 1 (a linear reward) if the ½ was meant as the Euclidean "
        "norm's root over the squared coordinates.",
        "Table I (every cell); grasping's continuous reward",
        view=lambda f: f"{reward_exponent(lambda d: f(_UnitTask, d)):g} (square root)"),
    UnstatedChoice(
        "bin_edges", "the discrete reward's bin edges",
        "“The discrete reward is simply found by discretizing the continuous reward to values "
        "+1, +0.5, −0.5 and −1” (Sec. IV-B)",
        "dppt.sim.tasks.reach.discretise",
        "each edge up to half a bin from today's: top [0.5, 1), middle [−0.5, 0.5], "
        "bottom [−1, −0.5]",
        "Today's edges round to the nearest level; a floor to the level below and a ceiling "
        "to the level above are the two ends.",
        "Table I's discrete columns",
        view=lambda f: ", ".join(f"{e:g}" for e in bin_edges(f))),
    UnstatedChoice(
        "target_region", "the reaching targets' region (area and centre)",
        "“learns to generate sequences of motor commands predictively to move its "
        "end-effector towards every point on a planar surface” (Sec. IV-B)",
        "dppt.sim.tasks.reach.Reach.region", "a quarter of today's area to today's, same centre",
        "Today's region is where the tool can point down at the table, the widest the arm "
        "allows. The paper's near-zero VPG and REPS rows, which start from the same prior as "
        "TRPO, suggest a smaller initial miss than ours; a quarter of the area, the smallest "
        "the behaviour-model study runs, halves the region's width and depth.",
        "Table I (every cell)",
        "behaviour-model study, `BehaviorStudyProtocol.region_areas` (1, 0.5, 0.25)",
        view=_region),
    UnstatedChoice(
        "training_targets", "distinct training targets per reaching trial",
        "“The table evaluates the deterministic policies for target points that already exist "
        "in the training set, as well as for novel targets” (Sec. IV-B)",
        "ReachingProtocol.training_targets", "1 to 25",
        "Each iteration has 25 attempts: one target repeated 25 times, or 25 distinct ones.",
        "Table I's training-target columns",
        "regime map, `RegimesProtocol.training_targets` (1, 5, 25)"),
    UnstatedChoice(
        "evaluation_targets", "evaluated targets per trial (training and novel)",
        "the same sentence: no number of evaluated targets",
        "ReachingProtocol.n_targets", "5 to 100",
        "It sets the noise of a trial's score, not its mean: a handful, as the paper's figures "
        "show one target at a time, to more than the 25 training targets.",
        "Table I's intervals"),
    UnstatedChoice(
        "object_placement", "where the object stood during the robot tasks",
        "“Each task is trained for 15 iterations, with 12 action attempts each ... roughly "
        "correspond to one hour of data collection” (Sec. IV-C); no placement",
        "RobotTasksProtocol.paper_placement", "one fixed spot to the whole task region",
        "An operator putting the object back by hand at a marked spot (design.md §8) gives "
        "the narrow end; the perception data's “different places over the table” "
        "(Sec. III-A) the wide one.",
        "Table II (every cell), the distractor costs",
        "regime map, `RegimesProtocol.placements` (fixed, ±3 cm, ±10 cm, whole region); "
        "Table II's two regimes"),
    UnstatedChoice(
        "unknown_distractors", "how much the unknown distractors look like the target",
        "“with unknown distractors never seen before” (Sec. IV-C)",
        "dppt.sim.tasks.base.DISTRACTOR_FAMILIES",
        "unlike the target in colour, size and shape, to the target's colour and size",
        "The paper names the condition only; the perception layer's misreads, and so the "
        "cost, grow as a distractor comes closer to the target's appearance.",
        "Table II's unknown column and the distractor costs",
        "the perception benchmark's colour families (object hue, near hue, table, other)",
        view=_distractors),
    UnstatedChoice(
        "throw_close", "the throw's “landed closely” radius",
        "“the ball hit the object (+2), landed closely (+1) or far (−1)” (Sec. IV-C)",
        "dppt.sim.tasks.throw.CLOSE_RADIUS", "0.1 m to 0.3 m",
        "From about twice the object's width (below that, close is a near hit) to half the "
        "throw region's width.",
        "Table II's throwing cells", view=lambda r: f"{r} m"),
    UnstatedChoice(
        "grasp_success", "what counts as a successful grasp",
        "“a successful grasp will get a reward of +2” (Sec. IV-C)",
        "dppt.sim.tasks.grasp.LIFT_CLEARANCE", "0.01 m to 0.1 m of lift",
        "From an object barely off the table to one clearly carried; today the base must end "
        "3 cm up with the grasp point between the fingers.",
        "Table II's grasping cells", view=lambda h: f"{h} m lift"),
    UnstatedChoice(
        "robot_gap", "how far the robot world is from the simulator",
        "“The trained behavior super-layers are used for the simulation and the real robotic "
        "tasks without any further modifications” (Sec. IV-B)",
        "dppt.sim.worlds.RobotPerturbation", "no gap (the `sim` world) to today's",
        "The lower end is a perfect simulator; the upper end is not argued from the paper: "
        "today's perturbations end the same trajectories 3–15 cm apart.",
        "Table II (every cell)", "`RobotTasksProtocol.trained_in` (robot, sim)",
        view=lambda cls: ", ".join(f"{f.name}={f.default}" for f in fields(cls))),
    UnstatedChoice(
        "trpo_step_size", "TRPO's KL step size",
        "“RLLAB ... with default parameters for implementations of VPG, REPS, TRPO and CEM” "
        "(Sec. IV-A)",
        "RobotTasksProtocol.max_kl", "0.01 to 0.05",
        "rllab's default is 0.01 and the paper kept rllab's defaults, so 0.01 is the reading; "
        "0.05, the regime map's other step size, is the check of that reading.",
        "Table II; Table I's TRPO rows (`ReachingProtocol.max_kl`)",
        "regime map, `RegimesProtocol.max_kls` (0.01, 0.05)"),
    UnstatedChoice(
        "policy_baseline", "the baseline of TRPO and VPG",
        "the same sentence: rllab's TRPO and VPG take a baseline as an argument, with no "
        "default",
        "ReachingProtocol.baseline", "none to linear",
        "rllab's examples use `LinearFeatureBaseline`; no baseline (b = 0) is the other end.",
        "Table I's TRPO and VPG rows; Table II"),
    UnstatedChoice(
        "policy_init_std", "the policy's initial standard deviation",
        "the same sentence (rllab's `GaussianMLPPolicy` defaults to 1)",
        "ReachingProtocol.init_std", "0.5 to 1",
        "1 is rllab's default; 0.5 halves the first iteration's exploration in the latent.",
        "Table I; Table II (`RobotTasksProtocol.init_std`)",
        "behaviour-model study, `BehaviorStudyProtocol.init_stds` (0.5, 1)"),
)


class _UnitTask:
    """A stand-in ``self`` for :meth:`dppt.sim.tasks.base.Task.distance_reward`."""

    distance_unit = DISTANCE_UNIT


def unstated_table() -> pd.DataFrame:
    """The registry as a table of strings (docs/unstated.md), one row per choice."""
    rows = [{"choice": c.choice, "paper": c.paper, "today": c.today(),
             "knob": f"`{c.knob}`" + ("" if is_protocol_knob(c.knob) else " (code)"),
             "plausible range": c.plausible, "why these ends": c.argument,
             "moves": c.moves, "varied in": c.varied or "–"} for c in REGISTRY]
    return pd.DataFrame(rows, index=pd.Index([c.name for c in REGISTRY], name="name"))


__all__ = ["REGISTRY", "UnstatedChoice", "bin_edges", "is_protocol_knob", "resolve",
           "reward_exponent", "unstated_table"]
