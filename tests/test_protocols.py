"""Protocols: one dataclass per stage, profiles as size overrides, validation before any work."""

from __future__ import annotations

import dataclasses

import pytest

from dppt.protocols import (
    PROFILES,
    PROTOCOLS,
    changed_knobs,
    is_reference,
    knob_names,
    make_protocol,
    protocol_hash,
)


def test_defaults_are_the_library_defaults_the_paper_uses():
    """Each protocol's defaults equal the defaults of the code its knobs reach."""
    from dppt.algos import TRPO, VPG
    from dppt.behavior.vae import VAEConfig
    from dppt.perception.train import PerceptionTrainConfig
    from dppt.policy import GaussianMLPPolicy

    b, vae = make_protocol("behavior"), VAEConfig()
    assert (b.epochs, b.latent_dim, b.kl_weight, b.lr, b.batch_size) == (
        vae.epochs, vae.latent_dim, vae.kl_weight, vae.lr, vae.batch_size)
    p, train = make_protocol("perception"), PerceptionTrainConfig()
    assert (p.lr, p.batch_size, p.smoothness_weight) == (train.lr, train.batch_size,
                                                         train.smoothness_weight)
    r = make_protocol("reaching")
    policy = GaussianMLPPolicy(2)
    trpo, vpg = TRPO(policy), VPG(policy)
    assert r.max_kl == trpo.max_kl and r.vpg_learning_rate == vpg.learning_rate
    assert r.init_std == pytest.approx(float(policy.std().mean()))
    assert make_protocol("robot_tasks").max_kl == trpo.max_kl


def test_profiles_only_change_sizes():
    for profile, stages in PROFILES.items():
        for stage, overrides in stages.items():
            hints = dataclasses.fields(PROTOCOLS[stage])
            sizes = {f.name for f in hints
                     if f.type in ("int", int, "tuple[int, ...]")} - {"seed"}
            assert set(overrides) <= sizes, (profile, stage, set(overrides) - sizes)
    tiny = make_protocol("reaching", "tiny")
    assert (tiny.trials, tiny.n_iterations, tiny.max_kl) == (2, 2, 0.01)


@pytest.mark.parametrize(("knobs", "message"), [
    ({"max_klx": 0.05}, r"unknown parameter\(s\) \['max_klx'\] for the reaching protocol: "
                        r"allowed \[.*'max_kl'"),
    ({"max_kl": "big"}, r"max_kl must be a float, got 'big'"),
    ({"trials": 2.5}, r"trials must be an int, got 2.5"),
    ({"trials": 0}, r"trials must be > 0, got 0"),
    ({"seed": -1}, r"seed must be >= 0, got -1"),
    ({"algorithms": ["ppo"]}, r"algorithms must be among \('trpo', 'vpg', 'reps', 'cem', "
                                   r"'trpo_replay', 'more'\)"),
    ({"algorithms": []}, r"algorithms must be a list of str"),
    ({"baseline": "value"}, r"baseline must be a str among \('linear', 'none'\)"),
])
def test_bad_knobs_name_the_parameter(knobs, message):
    with pytest.raises(ValueError, match=message):
        make_protocol("reaching", "tiny", **knobs)


def test_names_are_validated_and_put_in_canonical_order():
    p = make_protocol("reaching", "quick", algorithms="cem,trpo", variants=["faithful"])
    assert p.algorithms == ("trpo", "cem") and p.variants == ("faithful",)
    with pytest.raises(ValueError, match="profile must be one of"):
        make_protocol("reaching", "huge")
    with pytest.raises(ValueError, match="stage must be one of"):
        make_protocol("fig9")


def test_reference_protocol_and_run_hashes():
    assert is_reference(make_protocol("reaching"))
    assert not is_reference(make_protocol("reaching", "tiny"))
    ablation = make_protocol("reaching", max_kl=0.05)
    assert not is_reference(ablation) and changed_knobs(ablation) == {"max_kl": 0.05}
    assert protocol_hash(ablation) == protocol_hash(make_protocol("reaching", max_kl=0.05))
    assert protocol_hash(ablation) != protocol_hash(make_protocol("reaching"))
    # None means the profile's value
    assert make_protocol("reaching", "tiny", trials=None) == make_protocol("reaching", "tiny")


def test_every_knob_is_a_cli_flag():
    from dppt.cli import STAGE_COMMANDS, build_parser

    parser = build_parser()
    for command, (stage, _, fixed) in STAGE_COMMANDS.items():
        flags = {a.dest for a in parser._subparsers._group_actions[0].choices[command]._actions}
        assert set(knob_names(stage)) - {"profile", *fixed} <= flags, command
    args = parser.parse_args(["reaching", "--profile", "tiny", "--max-kl", "0.05",
                              "--algorithms", "trpo"])
    assert (args.max_kl, args.algorithms, args.trials) == (0.05, ["trpo"], None)


@pytest.mark.parametrize("argv", [["reaching", "--max-klx", "0.05"],
                                  ["reaching", "--max-kl", "big"],
                                  ["reaching", "--algorithms", "ppo"],
                                  ["robot-tasks", "--seeds", "two"]])
def test_bad_cli_flags_exit_before_any_work(argv, tmp_path, monkeypatch, capsys):
    from dppt.cli import main

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path / "cache"))
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert argv[1].lstrip("-").split("-")[0] in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()
