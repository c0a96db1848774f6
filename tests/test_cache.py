"""The cache knows the code: trial and model keys include the source they run; corrupt files in
the cache are reported with their path and rebuilt."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from dppt.io import REPO_ROOT

KEYS_SCRIPT = """
import json
from dppt.protocols import make_protocol
from dppt.reproduce.stages import STAGES
from dppt.behavior.model import behavior_model, model_key
from dppt.perception.model import model_key as perception_key, perception_model

keys = {"trials": {}, "models": {}}
for name, stage in STAGES.items():
    for t in stage.plan(make_protocol(name, "tiny")):
        c = t.config
        label = "/".join(str(getattr(c, f, "")) for f in
                         ("algorithm", "variant", "reward_type", "trial", "task", "measure",
                          "seed", "perception_variant", "trained_in", "variant", "regime",
                          "policy_search", "part"))
        keys["trials"][f"{name}:{type(c).__name__}:{label}"] = t.key
for b in ("grasp", "throw"):
    keys["models"][f"vae/{b}"] = model_key(behavior_model(b, "tiny"))
for v in ("paper", "robust"):
    keys["models"][f"perception/{v}"] = perception_key(*perception_model(v, "tiny"))
from dppt.experiments.observations import Batch
keys["store"] = Batch("grasp", "robot", "pm3cm", "none", (1, 2)).key
print(json.dumps(keys))
"""


def keys_of(package_root: Path) -> dict:
    done = subprocess.run([sys.executable, "-c", KEYS_SCRIPT], capture_output=True, text=True,
                          env={"PYTHONPATH": str(package_root), "MUJOCO_GL": "egl",
                               "PATH": "/usr/bin:/bin"}, timeout=300, cwd=package_root)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pkg")
    shutil.copytree(REPO_ROOT / "dppt", root / "dppt",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return root


@pytest.fixture(scope="module")
def original_keys(package_copy: Path) -> dict:
    return keys_of(package_copy)


def edited(package_copy: Path, relative: str, line: str, old: str | None = None):
    """A context: ``relative`` (in the copy) with one more line (or with ``old`` replaced by
    ``line``), restored afterwards."""
    import contextlib

    @contextlib.contextmanager
    def manager():
        path = package_copy / relative
        text = path.read_text()
        if old is None:
            path.write_text(text + line + "\n")
        else:
            assert old in text, f"{old!r} not in {relative}"
            path.write_text(text.replace(old, line, 1))
        try:
            yield
        finally:
            path.write_text(text)

    return manager()


def test_docstring_and_comment_edits_change_no_key(package_copy, original_keys):
    """The fingerprint hashes code, not prose: a reworded docstring (module and function), an
    added comment and blank lines re-run nothing; the same edit to a string that is code does."""
    trpo = "dppt/algos/trpo.py"
    text = (package_copy / trpo).read_text()
    first_doc = text.split('"""', 2)[1]
    with edited(package_copy, trpo, first_doc + " Reworded, at length.", old=first_doc), \
            edited(package_copy, "dppt/sim/camera.py", "\n\n# a comment on its own line\n"), \
            edited(package_copy, "dppt/protocols.py", 'import math  # why: a comment\n',
                   old="import math\n"):
        assert keys_of(package_copy) == original_keys
    with edited(package_copy, trpo, 'NOTE = """Reworded."""'):
        assert keys_of(package_copy)["trials"] != original_keys["trials"]


def test_keys_are_computed_from_the_copy_not_the_checkout(package_copy, original_keys):
    assert keys_of(package_copy) == original_keys  # stable between processes
    trials = original_keys["trials"]
    assert any(k.startswith("reaching:TrialConfig:trpo/") for k in trials)
    assert any(k.startswith("robot_tasks:RunConfig") for k in trials)


def test_an_algorithm_edit_reruns_its_trials_only(package_copy, original_keys):
    with edited(package_copy, "dppt/algos/trpo.py", "EDITED = 1  # a one-line edit"):
        keys = keys_of(package_copy)
    assert keys["models"] == original_keys["models"]  # no VAE or f_p is retrained
    changed = {k for k in keys["trials"] if keys["trials"][k] != original_keys["trials"][k]}
    # trpo_replay builds on trpo.py (TRPO's step), so its trials re-run too; more does not
    trpo = {k for k in keys["trials"]
            if k.startswith(("reaching:TrialConfig:trpo/", "reaching:TrialConfig:trpo_replay/",
                             "robot_tasks:", "regimes:", "draws:RunConfig:",
                             "behavior_study:TrialConfig:trpo/"))
            and "sb3_contrib" not in k and "/more/" not in k}
    assert changed == trpo, sorted(changed ^ trpo)
    assert not any(k.startswith(("behavior:", "perception:", "behavior_study:MeasureConfig"))
                   for k in changed)


@pytest.mark.parametrize("name", ["trpo_replay", "more"])
def test_a_plus_algorithm_edit_reruns_its_own_trials_only(package_copy, original_keys, name):
    with edited(package_copy, f"dppt/algos/{name}.py", "EDITED = 1"):
        keys = keys_of(package_copy)
    assert keys["models"] == original_keys["models"]
    changed = {k for k in keys["trials"] if keys["trials"][k] != original_keys["trials"][k]}
    assert changed and all(f":{name}/" in k or f"/{name}/" in k for k in changed), sorted(changed)
    assert any(k.startswith("reaching:") for k in changed)
    assert any(k.startswith("robot_tasks:") for k in changed)


def test_a_report_edit_changes_no_key(package_copy, original_keys):
    with edited(package_copy, "dppt/reproduce/report.py", "EDITED = 1"), \
            edited(package_copy, "dppt/analysis/tables.py", "EDITED = 1"):
        assert keys_of(package_copy) == original_keys


def test_a_camera_edit_invalidates_the_observation_store(package_copy, original_keys):
    with edited(package_copy, "dppt/sim/camera.py", "EDITED = 1"):
        keys = keys_of(package_copy)
    assert keys["store"] != original_keys["store"]


@pytest.mark.parametrize("relative", ["dppt/algos/trpo.py", "dppt/behavior/vae.py",
                                      "dppt/experiments/robot_tasks.py", "dppt/network.py"])
def test_only_the_render_code_invalidates_the_observation_store(package_copy, original_keys,
                                                                relative):
    with edited(package_copy, relative, "EDITED = 1"):
        keys = keys_of(package_copy)
    assert keys["store"] == original_keys["store"]
    assert keys["trials"] != original_keys["trials"]  # the edit itself is seen


def test_a_behaviour_edit_retrains_the_vaes_and_reruns_their_users(package_copy,
                                                                  original_keys):
    with edited(package_copy, "dppt/behavior/vae.py", "EDITED = 1"):
        keys = keys_of(package_copy)
    assert keys["models"]["vae/grasp"] != original_keys["models"]["vae/grasp"]
    assert keys["models"]["perception/paper"] == original_keys["models"]["perception/paper"]


# ------------------------------------------------------------------------- corrupt files
def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])


def flip_byte(path: Path) -> None:
    """Flip one byte in the middle of a file, keeping its size (what only a digest catches)."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", [truncate, flip_byte], ids=["truncated", "flipped"])
def test_corrupt_vae_checkpoint_is_rebuilt_with_a_warning_naming_it(tmp_path, monkeypatch,
                                                                   damage):
    import torch

    from dppt.behavior.model import checkpoint_stem, load_behavior

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    model, info = load_behavior("grasp", "tiny", progress=False)
    weights = {k: v.clone() for k, v in model.state_dict().items()}
    pt = checkpoint_stem(info["spec"]).with_suffix(".pt")
    damage(pt)
    with pytest.warns(RuntimeWarning, match=rf"corrupt or truncated cache file {pt}"):
        again, info2 = load_behavior("grasp", "tiny", progress=False)
    assert info2["trained"]
    assert all(torch.equal(weights[k], v) for k, v in again.state_dict().items())
    with warnings.catch_warnings():  # rebuilt: loads silently now
        warnings.simplefilter("error")
        assert not load_behavior("grasp", "tiny", progress=False)[1]["trained"]


def test_a_flipped_byte_in_the_weights_is_caught_only_by_the_digest(tmp_path):
    """Inside a tensor's data a flipped byte still loads (torch checks no CRC): the digest
    refuses it, naming the file; ``$DPPT_VERIFY=0`` (measuring the cost) loads it as it is."""
    import torch

    from dppt.checkpoint import CorruptCheckpoint, load_checkpoint, save_checkpoint

    module = torch.nn.Linear(64, 64)
    pt = save_checkpoint(tmp_path / "m", module, kind="linear", config={})
    data = bytearray(pt.read_bytes())
    offset = data.index(module.weight.detach().numpy().tobytes()[:16]) + 8
    data[offset] ^= 0x40
    pt.write_bytes(bytes(data))
    with pytest.raises(CorruptCheckpoint, match=rf"{pt}.*does not match its sha256 digest"):
        load_checkpoint(tmp_path / "m", torch.nn.Linear(64, 64), kind="linear")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_VERIFY", "0")
        other = torch.nn.Linear(64, 64)
        load_checkpoint(tmp_path / "m", other, kind="linear")
        assert not torch.equal(other.weight, module.weight)


@pytest.mark.parametrize("damage", [truncate, flip_byte], ids=["truncated", "flipped"])
def test_corrupt_behaviour_dataset_is_rebuilt_with_a_warning_naming_it(tmp_path, monkeypatch,
                                                                      damage):
    import numpy as np

    from dppt.behavior.dataset import build_dataset

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    first = build_dataset("grasp", 50, progress=False)
    (path,) = (tmp_path / "behavior").glob("grasp-*.npz")
    damage(path)
    with pytest.warns(RuntimeWarning, match=rf"corrupt or truncated cache file {path}"):
        again = build_dataset("grasp", 50, progress=False)
    assert np.array_equal(first.trajectories, again.trajectories) and path.exists()
    assert np.array_equal(first.outcomes, again.outcomes)


def test_corrupt_perception_dataset_is_rebuilt_with_a_warning_naming_it(tmp_path, monkeypatch):
    import numpy as np

    from dppt.perception.dataset import build_dataset, dataset_path
    from dppt.perception.model import perception_model

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    config, _ = perception_model("paper", "tiny")
    first = build_dataset(config, progress=False)
    path = dataset_path(config)
    flip_byte(path)
    with pytest.warns(RuntimeWarning, match=rf"corrupt or truncated cache file {path}"):
        again = build_dataset(config, progress=False)
    assert not again.cached and np.array_equal(first.images, again.images)
    assert build_dataset(config, progress=False).cached


def test_corrupt_checkpoint_metadata_is_reported_with_its_path(tmp_path):
    import torch

    from dppt.checkpoint import CorruptCheckpoint, load_checkpoint, save_checkpoint

    module = torch.nn.Linear(2, 2)
    pt = save_checkpoint(tmp_path / "m", module, kind="linear", config={})
    pt.with_suffix(".json").write_text('{"kind": "lin')
    with pytest.raises(CorruptCheckpoint, match=str(pt.with_suffix(".json"))):
        load_checkpoint(tmp_path / "m", module, kind="linear")
