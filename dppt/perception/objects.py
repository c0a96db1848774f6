"""Procedural distractor objects and their colours (docs/design.md §6, *Training set* and
*Held-out distractor benchmark*).

:func:`procedural_objects` ``(n, seed, colour, stream=...)`` describes ``n`` random objects
(JSON-able dicts), deterministic in ``(seed, stream)``: 1-3 primitives (``PRIMITIVES``) each,
stacked or side by side, some textured; ``colour`` colours them: :func:`robust_colours` for the
robust training pool (decoys of chosen colour bins, the rest ``COLOUR_EXCLUSION`` away from
:func:`excluded_colours`), :func:`bin_colour` of a colour family (``COLOUR_BINS``) for the
benchmark. :func:`procedural_model` is the perturbed ``robot`` world with the objects appended
as visual-only mocap bodies (the original bodies, geoms and joints keep their ids).
"""

from __future__ import annotations

import colorsys
import copy
import json
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

from dppt.sim.worlds import WorldConfig, load_model, perturb, scene_xml_path

COLOUR_EXCLUSION = 0.2  #: robust colours stay this far (RGB) from unknown/object colours
TEXTURED_FRACTION = 0.3  #: share of the parts with a checker or gradient texture
PRIMITIVES = ("box", "sphere", "cylinder", "capsule", "ellipsoid")
_GEOM_TYPES = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
               "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
               "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
               "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID}
ColourFn = Callable[[np.random.Generator, int], list[float]]  #: ``(rng, object i) -> RGB``


# ------------------------------------------------------------------------------ colours
def _geom_colour(model: mujoco.MjModel, geom: int) -> np.ndarray:
    mat = model.geom_matid[geom]
    return (model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[geom])[:3].astype(np.float64)


def excluded_colours(model: mujoco.MjModel | None = None) -> np.ndarray:
    """RGB colours the robust family must avoid: every ``unknown_*`` geom and the task object."""
    model = model if model is not None else load_model("robot")
    body_names = [model.body(model.geom_bodyid[g]).name for g in range(model.ngeom)]
    keep = [g for g, b in enumerate(body_names) if b.startswith("unknown_") or b == "object"]
    return np.stack([_geom_colour(model, g) for g in keep])


def _random_colour(rng: np.random.Generator, avoid: np.ndarray) -> list[float]:
    for _ in range(1000):
        rgb = np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 1.0),
                                           rng.uniform(0.25, 1.0)))
        if np.linalg.norm(avoid - rgb, axis=1).min() > COLOUR_EXCLUSION:
            return [float(c) for c in rgb]
    raise RuntimeError("could not sample a colour outside the excluded set")


def material_rgb(name: str, model: mujoco.MjModel | None = None) -> np.ndarray:
    """RGB of a material of the scene (``pikachu``: the object's yellow, ``table``)."""
    model = model if model is not None else load_model("robot")
    return model.mat_rgba[model.material(name).id][:3].astype(np.float64)


def hue_degrees(rgb: np.ndarray) -> float:
    return 360.0 * colorsys.rgb_to_hsv(*np.asarray(rgb, float))[0]


def hue_distance(a: float, b: float) -> float:
    """Angular distance of two hues (degrees, 0-180)."""
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


#: the colour families of decoys and of the benchmark
COLOUR_BINS = ("object_hue", "near_hue", "table", "other")
OBJECT_HUE_HALF_WIDTH = 15.0  #: degrees: ``object_hue`` colours lie within this of the yellow
NEAR_HUE_HALF_WIDTH = 45.0  #: degrees: ``near_hue`` colours lie 15-45° from the yellow
TABLE_COLOUR_HALF_WIDTH = 0.08  #: ``table`` colours: each RGB channel within this of the table


def bin_colour(rng: np.random.Generator, colour_bin: str) -> list[float]:
    """A random colour of a colour family.

    ``object_hue``: hue within ±15° of the object's yellow, saturation 0.6-1, value 0.7-1;
    ``near_hue``: the same but 15-45° from the yellow (ambers, oranges, limes);
    ``table``: every RGB channel within ±0.08 of the table's; ``other``: any hue at least 45°
    from the yellow, saturation 0-1, value 0.25-1.
    """
    yellow = hue_degrees(material_rgb("pikachu"))
    if colour_bin in ("object_hue", "near_hue"):
        if colour_bin == "object_hue":
            hue = yellow + rng.uniform(-OBJECT_HUE_HALF_WIDTH, OBJECT_HUE_HALF_WIDTH)
        else:
            hue = yellow + rng.choice([-1.0, 1.0]) * rng.uniform(OBJECT_HUE_HALF_WIDTH,
                                                                 NEAR_HUE_HALF_WIDTH)
        rgb = colorsys.hsv_to_rgb((hue % 360.0) / 360.0, rng.uniform(0.6, 1.0),
                                  rng.uniform(0.7, 1.0))
    elif colour_bin == "table":
        rgb = np.clip(material_rgb("table") + rng.uniform(-1, 1, 3) * TABLE_COLOUR_HALF_WIDTH,
                      0.0, 1.0)
    elif colour_bin == "other":
        hue = yellow + rng.uniform(NEAR_HUE_HALF_WIDTH, 360.0 - NEAR_HUE_HALF_WIDTH)
        rgb = colorsys.hsv_to_rgb((hue % 360.0) / 360.0, rng.uniform(0.0, 1.0),
                                  rng.uniform(0.25, 1.0))
    else:
        raise ValueError(f"colour_bin must be one of {COLOUR_BINS}, got {colour_bin!r}")
    return [float(c) for c in rgb]


def _part(rng: np.random.Generator, kind: str) -> dict[str, Any]:
    """One primitive: size (MuJoCo convention), quat, half height, footprint radius."""
    u = rng.uniform
    quat = [1.0, 0.0, 0.0, 0.0]
    if kind == "box":
        size = [u(0.01, 0.045), u(0.01, 0.045), u(0.01, 0.045)]
        half, foot = size[2], float(np.hypot(size[0], size[1]))
    elif kind == "sphere":
        size = [u(0.012, 0.04)]
        half = foot = size[0]
    elif kind == "cylinder":
        size = [u(0.01, 0.035), u(0.01, 0.05)]
        half, foot = size[1], size[0]
    elif kind == "capsule":
        size = [u(0.008, 0.025), u(0.01, 0.04)]
        if rng.uniform() < 0.5:  # lying down
            quat = [float(np.sqrt(0.5)), 0.0, float(np.sqrt(0.5)), 0.0]  # 90° about y
            half, foot = size[0], size[0] + size[1]
        else:
            half, foot = size[0] + size[1], size[0]
    else:  # ellipsoid
        size = [u(0.01, 0.045), u(0.01, 0.045), u(0.01, 0.045)]
        half, foot = size[2], max(size[0], size[1])
    return {"type": kind, "size": [float(s) for s in size], "quat": quat,
            "half": float(half), "foot": float(foot)}


def robust_colours(n: int, decoy_fraction: float, avoid: np.ndarray,
                   decoy_bins: tuple[str, ...] = ("object_hue", "table")) -> ColourFn:
    """Colours of the robust pool: its first ``round(decoy_fraction * n)`` objects are decoys
    (colour bins ``decoy_bins`` in turn), the others stay ``COLOUR_EXCLUSION`` away from the
    object's and the ``unknown`` family's colours."""
    n_decoys = round(decoy_fraction * n)

    def colour(rng: np.random.Generator, i: int) -> list[float]:
        if i < n_decoys:
            return bin_colour(rng, decoy_bins[i % len(decoy_bins)])
        return _random_colour(rng, avoid)
    return colour


# ------------------------------------------------------------------------------ objects
def procedural_objects(n: int, seed: int, colour: ColourFn, prefix: str = "robust", *,
                       stream: int) -> list[dict[str, Any]]:
    """``n`` random distractor descriptions (JSON-able), deterministic in ``(seed, stream)``:
    1-3 primitives each, stacked or side by side; ``colour(rng, i)`` colours object ``i``."""
    rng = np.random.default_rng([int(seed), int(stream)])
    objects = []
    for i in range(n):
        parts, base_colour = [], colour(rng, i)
        same_colour = rng.uniform() < 0.6
        top = 0.0
        for j in range(int(rng.integers(1, 4))):
            part = _part(rng, str(rng.choice(PRIMITIVES)))
            if j == 0 or rng.uniform() < 0.5:  # first part, or beside the previous: on the table
                if j:
                    angle = rng.uniform(0, 2 * np.pi)
                    r = parts[-1]["foot"] + part["foot"]
                    xy = [parts[-1]["pos"][0] + r * np.cos(angle),
                          parts[-1]["pos"][1] + r * np.sin(angle)]
                else:
                    xy = [0.0, 0.0]
                z = part["half"]
            else:  # stacked on top of the previous part
                xy = [parts[-1]["pos"][0] + rng.uniform(-0.01, 0.01),
                      parts[-1]["pos"][1] + rng.uniform(-0.01, 0.01)]
                z = top + part["half"]
            part["pos"] = [float(xy[0]), float(xy[1]), float(z)]
            part["rgba"] = [*(base_colour if same_colour else colour(rng, i)), 1.0]
            if rng.uniform() < TEXTURED_FRACTION:
                part["texture"] = {"builtin": str(rng.choice(["checker", "gradient"])),
                                   "rgb2": colour(rng, i)}
            top = max(top, z + part["half"])
            parts.append(part)
        objects.append({"name": f"{prefix}_{i}", "yaw": float(rng.uniform(0, 2 * np.pi)),
                        "parts": parts})
    return objects


def procedural_model(objects: list[dict[str, Any]]) -> mujoco.MjModel:
    """The perturbed ``robot`` world with visual-only mocap bodies for ``objects`` appended
    (parked at z = -1; the original bodies, geoms and joints keep their ids). A copy: the
    compiled model is cached, and a caller may edit its own."""
    return copy.copy(_procedural_model(json.dumps(objects)))


@lru_cache(maxsize=4)
def _procedural_model(objects_json: str) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(scene_xml_path())
    world = WorldConfig("robot")
    for obj in json.loads(objects_json):
        quat = [np.cos(obj["yaw"] / 2), 0.0, 0.0, np.sin(obj["yaw"] / 2)]
        body = spec.worldbody.add_body(name=obj["name"], mocap=True, pos=[0.0, 0.0, -1.0],
                                       quat=quat)
        for j, part in enumerate(obj["parts"]):
            size = part["size"] + [0.0] * (3 - len(part["size"]))
            geom = body.add_geom(type=_GEOM_TYPES[part["type"]], size=size, pos=part["pos"],
                                 quat=part["quat"], rgba=part["rgba"], contype=0,
                                 conaffinity=0, group=1)
            if "texture" in part:
                name = f"{obj['name']}_{j}"
                tex = part["texture"]
                spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_CUBE,
                                 builtin=getattr(mujoco.mjtBuiltin,
                                                 f"mjBUILTIN_{tex['builtin'].upper()}"),
                                 rgb1=part["rgba"][:3], rgb2=tex["rgb2"], width=32, height=32)
                mat = spec.add_material(name=name, rgba=[1.0, 1.0, 1.0, 1.0])
                mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
                geom.material = name
    model = spec.compile()
    perturb(model, world.p)
    return model


__all__ = ["COLOUR_BINS", "COLOUR_EXCLUSION", "PRIMITIVES", "ColourFn", "bin_colour",
           "excluded_colours", "hue_degrees", "hue_distance", "material_rgb",
           "procedural_model", "procedural_objects", "robust_colours"]
