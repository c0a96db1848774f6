"""Docstrings state contracts, not history: short module docstrings, and no commit hashes or
past run timings in any docstring of ``dppt`` (nor in the README).

Decisions, tuning history and measured figures belong in ``docs/design.md`` and
``docs/decisions.md``; a docstring cites the section instead.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "dppt"
MAX_MODULE_DOCSTRING_LINES = 20

#: Modules whose docstrings are being rewritten elsewhere and may still break a rule below.
#: Paths relative to the repository root. Empty it (and keep it empty) once they comply.
PENDING: set[str] = set()

# ------------------------------------------------------------------------------- detectors
#: 7 to 40 lowercase hex digits standing alone (not part of a longer word or a ``0x`` literal)
_HEX = re.compile(r"(?<![0-9A-Za-z_])(?!0x)[0-9a-f]{7,40}(?![0-9A-Za-z_])")


def commit_hashes(text: str) -> list[str]:
    """The strings of ``text`` that look like git commit hashes: word-bounded runs of 7-40
    lowercase hex digits with at least one digit and one letter (so neither a plain number nor
    a hex-looking word such as ``deadbeef`` counts); ``0x...`` literals are ignored."""
    found = []
    for m in _HEX.finditer(text):
        token = m.group()
        if text[max(0, m.start() - 2):m.start()] in ("0x", "0X"):
            continue
        if re.search(r"[0-9]", token) and re.search(r"[a-f]", token):
            found.append(token)
    return found


_NUM = r"\d+(?:[.,]\d+)?(?:\s*[–-]\s*\d+(?:[.,]\d+)?)?"  # a number or a range, "171–176"
_UNIT = r"(?:ms|s|sec|secs|seconds?|min|mins|minutes?|h|hrs?|hours?)"
_TIMING_PATTERNS = [
    # "41 min 39 s", "1 h 5 min": a clock reading of a run
    rf"\b\d+\s*(?:h|min)\s+{_NUM}\s*(?:min|s)\b",
    # "took 776 s", "ran in 63 s", "in 63 s", "took about 11 min", "measured 4.6 ms"
    rf"\b(?:took|takes|taking|lasted|ran|run|runs|finished|finishes|completed|needed|measured"
    rf"|in|after)"
    rf"(?:\s+(?:for|in))?\s+(?:about\s+|around\s+|roughly\s+|only\s+|~|≈)?{_NUM}\s*{_UNIT}\b",
    # "(55.1 min)", "(about 2 h)": a duration in parentheses
    rf"\(\s*(?:about\s+|~|≈)?{_NUM}\s*(?:min|minutes?|h|hours?)\s*\)",
    # "3.7 min": a fractional number of minutes or hours is a measurement, not a contract
    r"\b\d+\.\d+\s*(?:min|minutes?|h|hours?)\b",
    # "about 7 s", "~58 ms", "≈ 2 h": an approximate duration is a measured one
    rf"(?:\babout|\baround|\broughly|~|≈)\s*{_NUM}\s*{_UNIT}\b",
]
_TIMING = re.compile("|".join(f"(?:{p})" for p in _TIMING_PATTERNS))


def run_timings(text: str) -> list[str]:
    """The durations of past runs that ``text`` reports ("41 min 39 s", "took 776 s",
    "in 63 s", "(55.1 min)", "3.7 min", "about 7 s"). Durations that are part of a contract
    ("a 2 s trajectory", "the 0.01 s time step", "held for 0.1 s each", "at most 20 min",
    ``seconds`` as a field name) do not match."""
    return [m.group().strip() for m in _TIMING.finditer(text)]


def test_commit_hashes_detector():
    assert commit_hashes("fresh clone of a6b9abb (amended to fcfa527)") == ["a6b9abb", "fcfa527"]
    assert commit_hashes("see `e76e59d`, or 8d1960b3c0de42f1a8d1960b3c0de42f1a8d1960") == [
        "e76e59d", "8d1960b3c0de42f1a8d1960b3c0de42f1a8d1960"]
    assert commit_hashes("git:79c4296.") == ["79c4296"]
    for text in ("ROBUST_STREAM = 0x0b1ec7, BENCHMARK_STREAM = 0xbe7c4", "seed 1000003",
                 "20170924 and 12345678", "deadbeef and facade", "float32 bf16 sha256",
                 "1e-10", "the ABC1234DEF id", "x1234abcd and abc1234_5", "a 41-digit "
                 + "a" * 20 + "1" * 21):
        assert commit_hashes(text) == [], text


def test_run_timings_detector():
    positives = {
        "make reproduce 41 min 39 s, bf16": "41 min 39 s",
        "the robot stage took 776 s": "took 776 s",
        "the whole stage finished in 63 s": "in 63 s",
        "the reproduction (55.1 min) then": "(55.1 min)",
        "regimes needed 3.7 min": "3.7 min",
        "training took about 11 min on a busier machine": "took about 11 min",
        "built once per process (about 7 s at 2 cm)": "about 7 s",
        "~58 ms per forward + backward": "~58 ms",
        "each candidate trained in 171–176 s": "in 171–176 s",
        "the bare render measured 4.6 ms instead of 6.4 ms": "measured 4.6 ms",
    }
    for text, expected in positives.items():
        assert any(expected in found for found in run_timings(text)), (text, run_timings(text))
    negatives = [
        "maps one overhead image to a 2 s trajectory",
        "the 0.01 s time step of the physics",
        "``seconds``: wall-clock seconds of the trial, for the provenance",
        "held for ``DT_COMMAND`` = 0.1 s each (10 Hz), ``T`` = 20 commands = 2 s",
        "the gripper closes at command 14 (t = 1.4 s)",
        "simulated 0.2 s past the 2 s trajectory; 5 ms physics steps",
        "paper-size training at most 20 min (the bar is ≤ 50 ms per update)",
        "mean ± min-max band over seeds, within 2 cm, in [-1, 1]",
        "duration_seconds per stage; 30 ms later in robot",
    ]
    for text in negatives:
        assert run_timings(text) == [], (text, run_timings(text))


# ------------------------------------------------------------------------------- docstrings
def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _name(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _docstrings(path: Path) -> list[tuple[str, str]]:
    """``(where, docstring)`` of the module and of every class and function in it."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            text = ast.get_docstring(node)
            if text:
                where = "module" if isinstance(node, ast.Module) else f"{node.name} (line " \
                                                                       f"{node.lineno})"
                found.append((where, text))
    return found


def test_pending_lists_existing_modules():
    assert {p for p in PENDING if not (ROOT / p).exists()} == set()


def test_modules_are_found():
    names = {_name(p) for p in _modules()}
    assert {"dppt/__init__.py", "dppt/fingerprint.py", "dppt/reproduce/stages/base.py"} <= names


@pytest.mark.parametrize("path", _modules(), ids=_name)
def test_module_docstring_is_short(path: Path):
    if _name(path) in PENDING:
        pytest.skip("pending rewrite (PENDING)")
    text = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    lines = len(text.splitlines())
    assert lines <= MAX_MODULE_DOCSTRING_LINES, (
        f"{_name(path)}: the module docstring has {lines} lines (at most "
        f"{MAX_MODULE_DOCSTRING_LINES}); state the contract and cite docs/design.md §N")


@pytest.mark.parametrize("path", _modules(), ids=_name)
def test_docstrings_hold_no_history(path: Path):
    if _name(path) in PENDING:
        pytest.skip("pending rewrite (PENDING)")
    problems = [f"{where}: commit hash {h!r}" for where, text in _docstrings(path)
                for h in commit_hashes(text)]
    problems += [f"{where}: run timing {t!r}" for where, text in _docstrings(path)
                 for t in run_timings(text)]
    assert problems == [], (f"{_name(path)}: move history to docs/decisions.md\n"
                            + "\n".join(problems))


def test_readme_holds_no_history():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    problems = [f"commit hash {h!r}" for h in commit_hashes(text)]
    problems += [f"run timing {t!r}" for t in run_timings(text)]
    assert problems == [], "README.md:\n" + "\n".join(problems)
