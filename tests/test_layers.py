"""The package is layered: modules depend downwards only, with no import cycle."""

from __future__ import annotations

import ast
import pkgutil

import dppt
from dppt.fingerprint import imports
from dppt.io import REPO_ROOT

#: layers, lowest first: a module may import its own layer and those below
LAYERS = (
    ("dppt", "dppt.seeding", "dppt.io", "dppt.threads", "dppt.fingerprint", "dppt.stats",
     "dppt.protocols", "dppt.checkpoint"),
    ("dppt.sim",),
    ("dppt.behavior", "dppt.perception", "dppt.policy"),
    ("dppt.algos",),
    ("dppt.network",),
    ("dppt.experiments", "dppt.bench"),
    ("dppt.analysis",),
    ("dppt.reproduce",),
    ("dppt.cli",),
)


def layer(module: str) -> int:
    best = max((prefix for names in LAYERS for prefix in names
                if module == prefix or module.startswith(prefix + ".")), key=len)
    return next(i for i, names in enumerate(LAYERS) if best in names)


def modules() -> list[str]:
    return ["dppt"] + [m.name for m in pkgutil.walk_packages(dppt.__path__, "dppt.")]


def test_layers_depend_downwards_only():
    upward = [f"{m} (layer {layer(m)}) imports {i} (layer {layer(i)})"
              for m in modules() for i in imports(m) if layer(i) > layer(m)]
    assert not upward, "\n".join(upward)


def test_no_import_cycles():
    graph = {m: set(imports(m)) for m in modules()}
    state: dict[str, int] = {}
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in graph.get(m, ()):
            if state.get(n) == 1:
                cycles.append(path[path.index(n):] + [n])
            elif n not in state:
                visit(n, path + [n])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles


def test_cli_holds_no_library_code():
    """``dppt/cli.py`` only parses arguments and calls the library (private helpers, the
    parser, ``main``); no other module is a command-line module."""
    tree = ast.parse((REPO_ROOT / "dppt" / "cli.py").read_text())
    public = [n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)
              and not n.name.startswith("_")]
    assert set(public) <= {"add_knobs", "build_parser", "main"}, public
    assert not [m for m in modules() if m.endswith(".cli") and m != "dppt.cli"]


#: the machinery's rooms stay small enough to enter (lines per module)
MAX_LINES = 400
SMALL_ROOMS = ("dppt/reproduce", "dppt/analysis")


def test_the_machinery_rooms_are_small():
    big = [f"{path.relative_to(REPO_ROOT)}: {n} lines" for room in SMALL_ROOMS
           for path in sorted((REPO_ROOT / room).rglob("*.py"))
           if (n := len(path.read_text().splitlines())) > MAX_LINES]
    assert not big, f"over {MAX_LINES} lines: {big}"
