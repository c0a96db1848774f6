"""Every random stream's salt or seed offset is a named constant of ``dppt.seeding``: ints, no
two alike unless ``SHARED`` says so, and no bare copy of one anywhere else in the package."""

from __future__ import annotations

import ast
import pkgutil
import re
from collections import defaultdict
from pathlib import Path

import dppt
from dppt import seeding
from dppt.fingerprint import imports

#: values that ordinary code uses too (counts, sizes): a bare one is looked for in seed lists and
#: seed arithmetic only
ORDINARY = {1, 2, 500, 1000, 10_000}
SALT_NAME = re.compile(r"(^|_)(SEED\d*|STREAM|SALT)(_|$)")  #: a name that holds a salt


def constants() -> dict[str, object]:
    return {name: value for name, value in vars(seeding).items()
            if name.isupper() and name != "SHARED"}


def sources() -> dict[str, ast.Module]:
    """Every ``dppt`` module but ``dppt.seeding``, parsed."""
    out = {}
    for info in pkgutil.walk_packages(dppt.__path__, "dppt."):
        spec = info.module_finder.find_spec(info.name)
        if info.name != "dppt.seeding" and spec and (spec.origin or "").endswith(".py"):
            out[info.name] = ast.parse(Path(spec.origin).read_text())
    return out


def is_int(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is int


def test_every_constant_is_an_int():
    assert constants()
    assert all(type(v) is int for v in constants().values()), constants()


def test_no_two_streams_share_a_value_unless_allowed():
    by_value: dict[int, set[str]] = defaultdict(set)
    for name, value in constants().items():
        by_value[value].add(name)
    shared = {v: names for v, names in by_value.items() if len(names) > 1}
    assert shared == {v: set(names) for v, names in seeding.SHARED.items()}


def test_seeding_imports_nothing_from_the_package():
    assert imports("dppt.seeding") == ()


def bare_salts(tree: ast.Module) -> list[str]:
    """Where ``tree`` spells a salt out: a known value (outside :data:`ORDINARY`), an int
    literal in a seed list, a literal above 2 added to or multiplied with a seed, or an int
    given a ``*SEED*`` or ``*STREAM*`` name."""
    distinctive = {v for v in constants().values() if v not in ORDINARY}
    found = []
    for node in ast.walk(tree):
        if is_int(node) and node.value in distinctive:
            found.append(f"{node.lineno}: {node.value}")
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", "") in
              ("default_rng", "SeedSequence") and node.args
              and isinstance(node.args[0], ast.List | ast.Tuple)):
            found += [f"{e.lineno}: {e.value} in a seed list"
                      for e in node.args[0].elts if is_int(e)]
        elif isinstance(node, ast.Assign | ast.AnnAssign) and is_int(node.value):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            found += [f"{node.lineno}: {t.id} = {node.value.value}" for t in targets
                      if isinstance(t, ast.Name) and SALT_NAME.search(t.id)]
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Mult):
            for literal, other in ((node.left, node.right), (node.right, node.left)):
                if is_int(literal) and literal.value > 2 and "seed" in ast.unparse(other):
                    found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_bare_salt_in_the_package():
    found = [f"{module}:{where}" for module, tree in sources().items()
             for where in bare_salts(tree)]
    assert not found, "\n".join(found)


def test_the_scan_finds_bare_salts():
    code = ("a = np.random.default_rng([seed, 7919])\n"
            "b = np.random.default_rng([seed, trial, 3])\n"
            "c = OFFSET + 1000 * config.seed\n"
            "d = Scene(104729)\n"
            "SCENE_SEED = 500\n")
    assert sorted(f.split(":")[0] for f in bare_salts(ast.parse(code))) == ["1", "1", "2", "3",
                                                                            "4", "5"]


def test_pixel_noise_seed():
    assert seeding.pixel_noise_seed(3) == 3 * seeding.PIXEL_NOISE_FACTOR + 1
