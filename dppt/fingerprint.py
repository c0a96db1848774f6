"""Fingerprints of the package's own source code, so that cached work knows the code it ran
(docs/design.md §9, *Cache, checkpoints*).

:func:`code_fingerprint` ``(roots, exclude)`` is a 16-hex-digit hash of :func:`closure`: the
``dppt`` modules named as roots and every ``dppt`` module they import, directly or not (found
statically, function-level imports included, with the packages' ``__init__`` modules that
importing them runs). An excluded module is neither hashed nor followed unless it is a root; the
reaching and robot-task trials exclude the algorithms they do not train with. Each module
contributes :func:`code_text`: its source without docstrings and comments, trailing blanks and
blank lines, so a docstring or comment edit changes no fingerprint and any other edit, down to
a constant, changes the fingerprint of every closure that contains the module.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import io
import tokenize
from collections.abc import Iterable
from pathlib import Path

PACKAGE = "dppt"


@functools.cache
def _source(module: str) -> tuple[Path, bytes] | None:
    """The file and bytes of a ``dppt`` module (None if there is no such module)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ModuleNotFoundError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    path = Path(spec.origin)
    return path, path.read_bytes()


def _parents(module: str) -> list[str]:
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


@functools.cache
def imports(module: str) -> tuple[str, ...]:
    """The ``dppt`` modules that ``module`` imports anywhere in its source (sorted)."""
    found = _source(module)
    if found is None:
        return ()
    path, data = found
    is_package = path.name == "__init__.py"
    names: set[str] = set()
    for node in ast.walk(ast.parse(data, filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import
                base = module.split(".")[: len(module.split(".")) - node.level + is_package]
                parent = ".".join(base + ([node.module] if node.module else []))
            else:
                parent = node.module or ""
            names.add(parent)
            names.update(f"{parent}.{alias.name}" for alias in node.names)
    found_modules = set()
    for name in names:
        if name == PACKAGE or name.startswith(PACKAGE + "."):
            if _source(name) is not None:  # ``from dppt.x import function``: the module only
                found_modules.add(name)
    return tuple(sorted(found_modules))


def closure(roots: Iterable[str], exclude: Iterable[str] = ()) -> tuple[str, ...]:
    """Every ``dppt`` module that importing ``roots`` runs, without following ``exclude``."""
    roots, excluded = list(roots), set(exclude)
    for root in roots:
        if _source(root) is None:
            raise ValueError(f"no module {root!r} in the {PACKAGE} package")
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        for name in (*_parents(module), *imports(module)):
            if name not in seen and (name not in excluded or name in roots):
                todo.append(name)
    return tuple(sorted(m for m in seen if _source(m) is not None))


def code_fingerprint(roots: Iterable[str], exclude: Iterable[str] = ()) -> str:
    """A short hash of the source of :func:`closure` ``(roots, exclude)``."""
    return _fingerprint(tuple(roots), tuple(sorted(exclude)))


def _docstring_nodes(tree: ast.AST) -> list[ast.Expr]:
    """The docstring statements of every module, class and function of ``tree``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            first = node.body[0] if node.body else None
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                found.append(first)
    return found


@functools.cache
def code_text(module: str) -> str:
    """What a module's fingerprint hashes: its source without docstrings and comments, each
    line stripped of trailing blanks, blank lines dropped (the same on every Python version)."""
    found = _source(module)
    if found is None:
        raise ValueError(f"no module {module!r} in the {PACKAGE} package")
    path, data = found
    text = data.decode("utf-8")
    lines = text.splitlines(keepends=True)

    def column(row: int, byte_col: int) -> int:  # ast counts UTF-8 bytes, tokenize characters
        return len(lines[row - 1].encode("utf-8")[:byte_col].decode("utf-8"))

    spans = [((d.lineno, column(d.lineno, d.col_offset)),
              (d.end_lineno, column(d.end_lineno, d.end_col_offset)))
             for d in _docstring_nodes(ast.parse(data, filename=str(path)))]
    spans += [(t.start, t.end) for t in tokenize.generate_tokens(io.StringIO(text).readline)
              if t.type == tokenize.COMMENT]
    starts = [0]
    for line in lines:
        starts.append(starts[-1] + len(line))
    kept, position = [], 0
    for (row, col), (end_row, end_col) in sorted(spans):
        start = starts[row - 1] + col
        if start >= position:
            kept.append(text[position:start])
            position = starts[end_row - 1] + end_col
    kept.append(text[position:])
    return "\n".join(line.rstrip() for line in "".join(kept).splitlines() if line.strip())


@functools.cache
def _fingerprint(roots: tuple[str, ...], exclude: tuple[str, ...]) -> str:
    """Once per process: sources are read once too (:func:`_source`), planning a stage of a
    few hundred trials hashes them once."""
    h = hashlib.sha256()
    for module in closure(roots, exclude):
        h.update(module.encode() + b"\0" + code_text(module).encode() + b"\0")
    return h.hexdigest()[:16]


__all__ = ["closure", "code_fingerprint", "code_text", "imports"]
