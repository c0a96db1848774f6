"""Shared fixtures: tasks are built once per session (model compile + thread pool)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# the tests run the tiny profile in float32, a precision every CPU computes alike
os.environ.setdefault("DPPT_PRECISION", "float32")
# idle OpenMP threads sleep instead of spinning: with two pytest-xdist workers on two cores,
# a spinning torch pool starves the other worker (no result depends on it)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dppt.sim.kinematics import Kinematics  # noqa: E402
from dppt.sim.tasks import make_task  # noqa: E402


def pytest_collection_modifyitems(config, items):
    """Groups for pytest-xdist's ``--dist loadgroup`` (``make test`` runs two workers): a
    module's tests stay on one worker, so its module fixtures are built once, and the tests
    that read the session's ``tiny_reproduction`` share one worker, so it is run once."""
    for item in items:
        group = ("tiny_reproduction" if "tiny_reproduction" in item.fixturenames
                 else item.module.__name__)
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def kin():
    return Kinematics()


@pytest.fixture(scope="session")
def tasks():
    built = {}

    def get(name: str, world: str, **kw):
        key = (name, world, tuple(sorted(kw.items())))
        if key not in built:
            built[key] = make_task(name, world, **kw)
        return built[key]

    yield get
    for task in built.values():
        task.close()


@pytest.fixture(scope="session")
def model_cache(tmp_path_factory):
    """A cache holding the tiny grasp VAE (what the reaching stage loads), trained once per
    session: tests copy it into a cache of their own, so no test trains it again in a process
    of its own (a notebook kernel, a worker) where building its IK grid costs about 20 s."""
    from dppt.reproduce.stages import ReachingStage

    if ReachingStage().missing():
        pytest.skip(f"reaching stage: {ReachingStage().missing()}")
    path = tmp_path_factory.mktemp("models")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(path))
        from dppt.behavior.model import load_behavior

        load_behavior("grasp", "tiny", progress=False)
    return path


#: small tiny-profile runs of each stage (one behaviour, one perception variant)
TINY_OPTIONS = {"behavior": {"behaviors": ["grasp"]}, "perception": {"variants": ["paper"]},
                "robot_tasks": {"tasks": ["grasp"], "perception_variants": ["paper"],
                                "trained_in": ["robot"]},
                "regimes": {"tasks": ["grasp"], "placements": ["fixed", "whole_region"],
                            "max_kls": [0.01]},
                "draws": {"policy_searches": ["trpo"], "tasks": ["grasp"], "regimes": ["paper"]},
                "behavior_study": {"latent_dims": [2], "draws": 1, "linear_latent_dims": [2],
                                   "region_areas": [1.0, 0.25], "init_stds": [1.0]}}


@pytest.fixture(scope="session")
def tiny_reproduction(model_cache, tmp_path_factory):
    """``reproduce("tiny")`` of every stage with the small knobs of ``TINY_OPTIONS``, in a cache
    of its own holding only the session's models, run once per session for the tests that read
    its outputs: ``(out, record, warnings it raised)``."""
    import shutil
    import warnings

    from dppt.reproduce import reproduce

    root = tmp_path_factory.mktemp("tiny_reproduction")
    shutil.copytree(model_cache, root / "cache")
    with pytest.MonkeyPatch.context() as mp, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mp.setenv("DPPT_CACHE", str(root / "cache"))
        record = reproduce("tiny", out=root / "out", progress=False, stage_knobs=TINY_OPTIONS)
    return root / "out", record, caught


@pytest.fixture(scope="module")
def robot_cache(tmp_path_factory):
    """A fresh ``DPPT_CACHE`` for a test module of robot runs (the frozen ``f_p`` cached per
    process is dropped before and after)."""
    from dppt.experiments.observations import frozen_perception

    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(path))
        frozen_perception.cache_clear()
        yield path
        frozen_perception.cache_clear()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
