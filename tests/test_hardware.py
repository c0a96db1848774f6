"""Device and precision (dppt.hardware): resolution, errors, keys, provenance, bf16 training."""

import dataclasses

import numpy as np
import pytest
import torch

from dppt import hardware
from dppt.behavior.model import behavior_model
from dppt.behavior.model import model_key as vae_model_key
from dppt.behavior.vae import VAEConfig, train_vae
from dppt.cli import main
from dppt.hardware import Hardware, resolve
from dppt.perception.model import model_key, perception_model
from dppt.perception.spatial_autoencoder import SpatialAutoencoderConfig
from dppt.perception.train import PerceptionTrainConfig, train_spatial_autoencoder
from dppt.protocols import make_protocol

cpu_only = pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
TINY_NET = SpatialAutoencoderConfig(image_size=64, conv_channels=(8, 8, 4),
                                    conv_kernels=(5, 3, 3), conv_strides=(2, 1, 1),
                                    decoder_hidden=(32,), recon_size=12)


@pytest.fixture(autouse=True)
def clean_env(monkeypatch):
    monkeypatch.delenv(hardware.DEVICE_ENV, raising=False)
    monkeypatch.delenv(hardware.PRECISION_ENV, raising=False)


def _data(n=24, size=64, r=12, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return (torch.randn(n, 3, size, size, generator=gen), torch.rand(n, r, r, generator=gen),
            np.arange(n) // 4)


@cpu_only
def test_cpu_and_auto_name_the_same_models_on_a_cpu_only_machine(monkeypatch):
    assert resolve("auto") == resolve("cpu") and resolve().device == "cpu"
    keys = {}
    for device in ("cpu", "auto"):
        monkeypatch.setenv(hardware.DEVICE_ENV, device)
        data, train = perception_model("paper", "tiny")
        keys[device] = (model_key(data, train), vae_model_key(behavior_model("grasp", "tiny")))
    assert keys["cpu"] == keys["auto"]


@cpu_only
def test_cpu_and_auto_train_identical_networks():
    models = []
    for device in ("cpu", "auto"):
        hw = resolve(device, "float32")
        config = PerceptionTrainConfig(model=TINY_NET, epochs=2, batch_size=8,
                                       device=hw.device, precision=hw.precision)
        models.append(train_spatial_autoencoder(*_data(), config, progress=False)[0])
    for a, b in zip(models[0].state_dict().values(), models[1].state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)


@cpu_only
def test_unavailable_choices_are_errors_not_fallbacks(monkeypatch, capsys):
    with pytest.raises(ValueError, match="no CUDA device"):
        resolve("cuda")
    assert main(["train-behavior", "--profile", "tiny", "--device", "cuda"]) == 2
    assert "no CUDA device" in capsys.readouterr().err
    monkeypatch.setenv(hardware.DEVICE_ENV, "tpu")
    with pytest.raises(ValueError, match="DPPT_DEVICE must be one of"):
        resolve()


def test_bf16_is_off_where_the_cpu_lacks_it(monkeypatch):
    monkeypatch.setattr(hardware, "bf16_supported", lambda device: False)
    assert resolve("cpu", "auto") == Hardware("cpu", "float32")
    with pytest.raises(ValueError, match="no native bf16"):
        resolve("cpu", "bf16")
    data, train = perception_model("paper", "tiny")
    assert train.precision == "float32"
    assert behavior_model("grasp", "tiny").vae.precision == "float32"


def test_bf16_is_on_where_the_cpu_has_it(monkeypatch):
    monkeypatch.setattr(hardware, "bf16_supported", lambda device: True)
    assert resolve("cpu", "auto") == Hardware("cpu", "bf16")
    assert Hardware("cpu", "bf16").channels_last and not Hardware("cpu").channels_last


def test_precision_is_part_of_every_model_key(monkeypatch):
    monkeypatch.setattr(hardware, "bf16_supported", lambda device: True)
    keys = {}
    for precision in ("float32", "bf16"):
        monkeypatch.setenv(hardware.PRECISION_ENV, precision)
        data, train = perception_model("paper", "tiny")
        assert train.precision == precision
        spec = behavior_model("grasp", "tiny")
        assert spec.vae.precision == precision
        keys[precision] = (model_key(data, train)["train"], vae_model_key(spec))
    assert keys["float32"][0] != keys["bf16"][0] and keys["float32"][1] != keys["bf16"][1]


def test_configs_reject_unresolved_choices():
    with pytest.raises(ValueError, match="resolved device"):
        PerceptionTrainConfig(device="auto")
    with pytest.raises(ValueError, match="resolved device"):
        VAEConfig(precision="auto")


@pytest.mark.skipif(not hardware.bf16_supported("cpu"), reason="CPU without native bf16")
@pytest.mark.parametrize("net", [TINY_NET, dataclasses.replace(TINY_NET, conv_kernels=(4, 3, 3))],
                         ids=["direct", "space-to-depth first layer"])
def test_bf16_training_learns_like_float32_and_returns_a_plain_cpu_model(net):
    inputs, targets, ids = _data(48)
    finals = {}
    for precision in ("float32", "bf16"):
        config = PerceptionTrainConfig(model=net, epochs=6, batch_size=8,
                                       precision=precision)
        model, history = train_spatial_autoencoder(inputs, targets, ids, config, progress=False)
        finals[precision] = history["recon_loss"][-1]
        assert history["recon_loss"][-1] < history["recon_loss"][0]
        conv = model.conv[0].weight
        assert conv.device.type == "cpu" and conv.dtype == torch.float32
        assert conv.is_contiguous()  # not channels-last: same model as a loaded checkpoint
    assert abs(finals["bf16"] - finals["float32"]) < 0.1 * finals["float32"]
    u = np.random.default_rng(0).normal(0, 0.3, (64, 20, 7))
    vae, history = train_vae(u, VAEConfig(epochs=3, batch_size=16, precision="bf16"),
                             progress=False, held_out=u[:8])
    assert next(vae.parameters()).dtype == torch.float32 and len(history["held_out_recon"]) == 3


def test_epoch_curves_do_not_change_the_model():
    config = PerceptionTrainConfig(model=TINY_NET, epochs=3, batch_size=8)
    seen = []
    plain, _ = train_spatial_autoencoder(*_data(), config, progress=False)
    curved, history = train_spatial_autoencoder(
        *_data(), config, progress=False,
        on_epoch=lambda epoch, model: seen.append((epoch, model.training)) or {"x": epoch})
    assert seen == [(1, False), (2, False), (3, False)] and history["x"] == [1, 2, 3]
    for a, b in zip(plain.state_dict().values(), curved.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_provenance_records_the_resolved_hardware(tmp_path, monkeypatch):
    from dppt.reproduce.stages import base_provenance, get_stage
    from dppt.reproduce.sweep import SweepResult

    monkeypatch.setenv(hardware.PRECISION_ENV, "float32")
    stage = get_stage("perception")
    sweep = SweepResult(trials=[], results=[], seconds=[], cached=0, wall_seconds=0.0)
    record = base_provenance(stage, make_protocol("perception", "tiny"), sweep)
    assert {k: record["hardware"][k] for k in ("device", "precision")} == {
        "device": resolve().device, "precision": "float32"}
    assert record["hardware"]["compute"] == hardware.compute_class()
    assert set(record["hardware"]["instruction_sets"]) == set(hardware.ISA_CAPS)


def _levels(monkeypatch, **levels):
    """Pretend the libraries compute at these instruction-set levels."""
    monkeypatch.setattr(hardware, "instruction_sets", lambda: dict(levels))


def test_the_compute_class_names_precision_and_instruction_set(monkeypatch):
    _levels(monkeypatch, aten="AVX2", onednn="AVX2", mkl="AVX2", numpy="AVX2")
    assert hardware.compute_class(Hardware("cpu", "float32")) == hardware.REFERENCE_CLASS
    assert hardware.compute_key(Hardware("cpu", "float32")) == ()  # the reference's keys
    assert hardware.compute_class(Hardware("cpu", "bf16")) == "cpu/bf16/AVX2"
    _levels(monkeypatch, aten="AVX2", onednn="AVX2", mkl="AVX512", numpy="AVX512")
    mixed = hardware.compute_class(Hardware("cpu", "float32"))
    assert mixed == "cpu/float32/mixed(aten=AVX2,onednn=AVX2,mkl=AVX512,numpy=AVX512)"
    assert hardware.compute_key(Hardware("cpu", "float32")) == (mixed,)


def test_models_and_trials_of_two_compute_classes_never_share_a_key(monkeypatch):
    from dppt.reproduce.sweep import trial_key

    monkeypatch.setenv(hardware.PRECISION_ENV, "float32")
    keys = {}
    for isa in ("AVX2", "AVX512"):
        _levels(monkeypatch, aten=isa, onednn=isa, mkl=isa, numpy=isa)
        data, train = perception_model("paper", "tiny")
        keys[isa] = (model_key(data, train)["train"], vae_model_key(behavior_model(
            "grasp", "tiny")), trial_key("reaching", {"seed": 0}))
    assert all(a != b for a, b in zip(keys["AVX2"], keys["AVX512"], strict=True))


def test_level_is_the_lower_of_the_cap_and_the_cpu():
    assert hardware._level("", "AVX512") == "AVX512"  # no cap: the CPU's
    assert hardware._level("AVX2", "AVX512") == "AVX2"
    assert hardware._level("avx512_core_amx", "AVX2") == "AVX2"  # a cap cannot widen
    assert hardware._level("SSE41", "AVX512") == "DEFAULT"


def test_the_reference_environment_caps_every_library_and_refuses_other_classes(monkeypatch):
    monkeypatch.setattr("dppt.hardware.cpu_isa", lambda: "AVX512")
    env = hardware.reference_environment({"PATH": "/bin"})
    assert env["PATH"] == "/bin" and hardware.in_reference_environment(env)
    assert {env[v] for v in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA",
                             "MKL_ENABLE_INSTRUCTIONS")} == {"avx2", "AVX2"}
    assert "X86_V4" in env["NPY_DISABLE_CPU_FEATURES"] and env[hardware.PRECISION_ENV] == "float32"
    assert not hardware.in_reference_environment({"PATH": "/bin"})
    with pytest.raises(ValueError, match="float32"):
        hardware.reference_environment({hardware.PRECISION_ENV: "bf16"})
    with pytest.raises(ValueError, match="CPU"):
        hardware.reference_environment({hardware.DEVICE_ENV: "cuda"})
    monkeypatch.setattr("dppt.hardware.cpu_isa", lambda: "DEFAULT")
    with pytest.raises(ValueError, match="AVX2"):
        hardware.reference_environment({})


def test_compute_reference_refuses_another_precision_before_any_work(capsys):
    assert main(["train-behavior", "--profile", "tiny", "--compute", "reference",
                 "--precision", "bf16"]) == 2
    assert "reference" in capsys.readouterr().err


def test_import_dppt_flushes_denormals_in_new_threads_too():
    import threading

    tiny = torch.tensor([1e-40], dtype=torch.float32)
    assert float(tiny * 1.0) == 0.0  # this thread (tests import dppt first)
    seen = []
    thread = threading.Thread(target=lambda: seen.append(float(tiny * 1.0)))
    thread.start()
    thread.join()
    assert seen == [0.0]


def test_compute_reference_runs_the_command_again_with_every_cap(monkeypatch):
    import subprocess

    calls = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, env, check: calls.append((cmd, env))
                        or subprocess.CompletedProcess(cmd, 3))
    for cap in hardware.REFERENCE_ENV:
        monkeypatch.delenv(cap, raising=False)
    argv = ["train-behavior", "--profile", "tiny", "--compute", "reference"]
    assert main(argv) == 3  # the child's exit status
    (cmd, env), = calls
    assert cmd[1:] == ["-m", "dppt.cli", *argv] and hardware.in_reference_environment(env)


def test_a_process_in_the_reference_environment_computes_in_the_reference_class():
    import subprocess
    import sys

    env = hardware.reference_environment()
    out = subprocess.run([sys.executable, "-c", "from dppt.hardware import compute_class; "
                          "print(compute_class())"], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == [hardware.REFERENCE_CLASS]
