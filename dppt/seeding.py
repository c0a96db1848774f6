"""Every named random stream of the package: its salt, seed offset or stride (docs/design.md §10,
*Reproducible*).

A *salt* is an entry of the seed list of a ``np.random.default_rng`` (``[seed, SALT]``): it keeps
that stream apart from every other generator seeded from the same numbers. An *offset* or
*stride* moves a family of seeds (scenes, networks) away from the others. Each name keys one
stream; no two share a value unless :data:`SHARED` lists them, with the reason
(``tests/test_seeding.py``). A changed value changes results: these are part of the method.

This module imports nothing from ``dppt``: every layer may use it.
"""

from __future__ import annotations

# ------------------------------------------------------------------- scenes and the camera
SCENE_LAYOUT_STREAM = 7919  #: ``Task.make_scene``: object and distractors, ``[scene seed, ·]``
EXECUTION_NOISE_STREAM = 15485863  #: robot world's execution noise, ``[noise seed, ·]``
PIXEL_NOISE_FACTOR = 104729  #: camera pixel noise of a scene: :func:`pixel_noise_seed`
TRAINING_SCENES_STREAM = 0x5CE4E  #: training scene seeds, ``[·, task, ..., seed, iteration]``
EVAL_SEED_OFFSET = 1_000_003  #: Table II evaluation scenes: offset + stride · run seed + i
EVAL_SEED_STRIDE = 1000  #: Table II evaluation scenes: seeds per run seed
DIAGNOSIS_SCENE_SEED = 500  #: first scene seed of the Table II diagnosis

# ------------------------------------------------------------------------------- reaching
REACH_TARGETS_STREAM = 0x7EAC  #: a reaching trial's targets (training, novel), ``[seed, trial, ·]``
REACH_REFERENCES_STREAM = 0xCE11  #: the reaching references' prior samples, ``[seed, ·]``

# ------------------------------------------------------------------------------ behaviour
THROW_REWARD_STREAM = 2017  #: objects of the behaviour evaluation's throws, ``[seed, ·]``
VAE_NOISE_SEED_OFFSET = 1  #: the VAE's reparameterisation noise: torch seed = VAE seed + offset
STUDY_MEASURES_STREAM = 0x57D7  #: a study model's measures: prior samples, anchors, ``[seed, ·]``

# ----------------------------------------------------------------------------- perception
DATASET_BASES_STREAM = 0xBA5E  #: the training set's base positions, ``[dataset seed, ·]``
DATASET_WALK_STREAM = 0xD15  #: a base image's displacement walk, ``[dataset seed, base, ·]``
DATASET_DISTRACTOR_STREAM = 1  #: a variant's distractors, ``[dataset seed, base, variant, ·]``
DATASET_NOISE_STREAM = 2  #: a variant's camera-noise seed, ``[dataset seed, base, variant, ·]``
ROBUST_POOL_STREAM = 0x0B1EC7  #: the robust pool's procedural objects, ``[dataset seed, ·]``
BENCHMARK_SEED = 20_170_924  #: the held-out benchmark's objects and placements
BENCHMARK_STREAM = 0xBE7C4  #: benchmark objects ``[seed, ·]`` and scenes ``[scene, seed, ·]``
READOUT_FIT_SEED0 = 500_000  #: scene seeds of the read-out fit images (+ stride · eval seed)
READOUT_HELD_SEED0 = 700_000  #: scene seeds of the held-out evaluation images (likewise)
READOUT_SEED_STRIDE = 10_000  #: read-out scene seeds per evaluation seed

# ------------------------------------------------------------------------------- training
DRAW_SEED_STRIDE = 100_000  #: training draw d trains its networks from seed + stride · d
RESTART_SEED_STRIDE = 1000  #: perception restart k trains from seed + stride · k

#: values two names share on purpose: value -> the names (each keys a different generator)
SHARED: dict[int, tuple[str, ...]] = {
    # scene seeds of a run's evaluation vs network seeds of a perception restart
    1000: ("EVAL_SEED_STRIDE", "RESTART_SEED_STRIDE"),
    # the last entry of a dataset variant's numpy seed list vs an offset of the VAE's torch seed
    1: ("DATASET_DISTRACTOR_STREAM", "VAE_NOISE_SEED_OFFSET"),
}


def pixel_noise_seed(scene_seed: int) -> int:
    """The camera-noise seed of scene ``scene_seed`` (``Task.observe`` and the observation
    store draw the same noise from it)."""
    return scene_seed * PIXEL_NOISE_FACTOR + 1
