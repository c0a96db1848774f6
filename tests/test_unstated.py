"""The registry of the setup choices the paper leaves unstated (dppt.analysis.unstated)."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from dppt.analysis import unstated
from dppt.analysis.unstated import REGISTRY, bin_edges, is_protocol_knob, resolve, reward_exponent
from dppt.protocols import PROTOCOLS, make_protocol
from dppt.sim.tasks.reach import discretise

#: the choices the registry must name at least (a reading of Table I or II moves with each)
REQUIRED = {"distance_unit", "reward_exponent", "bin_edges", "target_region",
            "evaluation_targets", "object_placement", "unknown_distractors", "robot_gap",
            "trpo_step_size"}


def test_the_registry_names_every_required_choice_once_in_full():
    names = [c.name for c in REGISTRY]
    assert len(names) == len(set(names)) and len(names) >= 8
    assert REQUIRED <= set(names), sorted(REQUIRED - set(names))
    for c in REGISTRY:
        assert c.paper and c.plausible and c.argument and c.moves, c.name
        assert "Sec. " in c.paper or c.paper.startswith("the same sentence"), c.name


@pytest.mark.parametrize("choice", REGISTRY, ids=[c.name for c in REGISTRY])
def test_every_knob_exists(choice):
    head, _, field = choice.knob.partition(".")
    if is_protocol_knob(choice.knob):
        cls = next(c for c in PROTOCOLS.values() if c.__name__ == head)
        assert field in {f.name for f in fields(cls)}, f"{choice.knob} is no protocol knob"
        stage = next(s for s, c in PROTOCOLS.items() if c is cls)
        assert resolve(choice.knob) == getattr(make_protocol(stage, "paper"), field)
    else:
        assert choice.knob.startswith("dppt."), "a code knob is a path into the package"
        assert resolve(choice.knob) is not None
    assert choice.today()


def test_a_renamed_knob_fails_loudly():
    with pytest.raises(LookupError, match="no knob"):
        resolve("ReachingProtocol.n_targetz")
    with pytest.raises(LookupError, match="no 'CLOSE_RADIUZ'"):
        resolve("dppt.sim.tasks.throw.CLOSE_RADIUZ")


def test_todays_value_is_read_from_the_knob(monkeypatch):
    """No value is written twice: a changed constant changes the registry's today."""
    close = next(c for c in REGISTRY if c.name == "throw_close")
    assert close.today() == "0.2 m"
    monkeypatch.setattr("dppt.sim.tasks.throw.CLOSE_RADIUS", 0.25)
    assert close.today() == "0.25 m"


def test_bin_edges_recover_a_known_discretisation():
    def known(r):
        return np.select([r >= 0.6, r >= -0.1, r > -0.8], [1.0, 0.5, -0.5], default=-1.0)

    assert bin_edges(known) == (0.6, -0.1, -0.8)
    assert bin_edges(discretise) == (0.75, 0.0, -0.75)


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0])
def test_reward_exponent_recovers_a_known_exponent(k):
    assert reward_exponent(lambda d: 1.0 - (d / 0.1) ** k) == pytest.approx(k)


def test_todays_reward_is_the_printed_square_root():
    exponent = next(c for c in REGISTRY if c.name == "reward_exponent")
    assert exponent.today().startswith("0.5 ")


def test_the_unknown_distractors_are_read_from_the_scene():
    text = next(c for c in REGISTRY if c.name == "unknown_distractors").today()
    assert text.startswith("4 bodies")
    hues = [int(part.split()[-1].rstrip("°")) for part in text.split(": ")[1].split(", ")]
    assert len(hues) == 4 and all(0 <= h <= 180 for h in hues)
    assert min(hues) < 15, "one unknown distractor shares the target's hue family"


def test_the_table_has_a_row_per_choice_with_its_kind():
    table = unstated.unstated_table()
    assert list(table.index) == [c.name for c in REGISTRY]
    for c in REGISTRY:
        assert table.loc[c.name, "knob"].endswith("(code)") != is_protocol_knob(c.knob)
