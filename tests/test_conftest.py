"""tests/conftest.py: every test it schedules first is still a test of the suite."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import LONG_TESTS

ROOT = Path(__file__).resolve().parent.parent


def _test_functions(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}


def test_every_long_test_names_a_test_function():
    missing = []
    for nodeid in LONG_TESTS:
        file, _, name = nodeid.partition("::")
        path = ROOT / file
        if not path.is_file() or name.split("[")[0] not in _test_functions(path):
            missing.append(nodeid)
    assert not missing, f"tests/conftest.py LONG_TESTS names tests that no longer exist: {missing}"


def test_long_tests_are_listed_longest_first():
    seconds = list(LONG_TESTS.values())
    assert seconds == sorted(seconds, reverse=True) and all(s > 0 for s in seconds)
