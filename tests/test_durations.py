"""tests/durations.py: the pool's order (lanes of worksteal's sizes, longest first, shared fixtures together) and
its recorded file (every test it names is still a test of the suite)."""

from __future__ import annotations

import ast
import json
import random
from pathlib import Path

import pytest

from tests import durations

ROOT = Path(__file__).resolve().parent.parent


def _test_functions(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}


def test_every_recorded_test_names_a_test_function():
    missing = []
    for nodeid in durations.load():
        file, _, name = nodeid.partition("::")
        path = ROOT / file
        if not path.is_file() or name.split("[")[0] not in _test_functions(path):
            missing.append(nodeid)
    assert not missing, f"{durations.DURATIONS_FILE} names tests that no longer exist: {missing}"


def test_lane_sizes_are_worksteals_first_schedule():
    assert durations.lane_sizes(1315, 2) == [657, 658]
    assert durations.lane_sizes(10, 3) == [3, 3, 4]
    assert durations.lane_sizes(1, 2) == [0, 1]
    with pytest.raises(ValueError, match="at least 1 worker"):
        durations.lane_sizes(5, 0)


def _lanes(ordered: list[str], sizes: list[int]) -> list[list[str]]:
    out, i = [], 0
    for n in sizes:
        out.append(ordered[i:i + n])
        i += n
    return out


def test_two_lanes_of_equal_count_and_nearly_equal_time_each_longest_first():
    rng = random.Random(3)
    secs = {f"t{i}": (rng.uniform(5, 60) if i < 20 else rng.uniform(0, 1)) for i in range(301)}
    items = list(secs)
    ordered = durations.order(items, secs.__getitem__, lambda it: None, 2)
    assert sorted(ordered) == sorted(items)
    lanes = _lanes(ordered, durations.lane_sizes(len(items), 2))
    totals = [sum(secs[t] for t in lane) for lane in lanes]
    assert abs(totals[0] - totals[1]) <= max(secs.values())  # LPT: within one test of each other
    for lane in lanes:
        assert [secs[t] for t in lane] == sorted((secs[t] for t in lane), reverse=True)
    # sorted longest first into halves (the old order) would have put every long test in the first lane
    old = _lanes(sorted(items, key=lambda t: -secs[t]), durations.lane_sizes(len(items), 2))
    assert abs(sum(secs[t] for t in old[0]) - sum(secs[t] for t in old[1])) > 10 * abs(totals[0] - totals[1])


def test_a_shared_fixtures_tests_stay_together_in_collection_order():
    secs = {"a1": 1.0, "a2": 9.0, "a3": 1.0, "b": 5.0, "c": 4.0, "d": 0.0}
    group = {"a1": "A", "a2": "A", "a3": "A"}.get
    for workers in (1, 2):
        ordered = durations.order(list(secs), secs.__getitem__, group, workers)
        i = ordered.index("a1")
        assert ordered[i:i + 3] == ["a1", "a2", "a3"]
        assert sorted(ordered) == sorted(secs)
    assert durations.order(list(secs), secs.__getitem__, group, 1)[:3] == ["a1", "a2", "a3"]  # 11 s: first


def test_one_worker_is_longest_first_ties_in_collection_order():
    secs = {"x": 1.0, "y": 3.0, "z": 1.0, "w": 2.0}
    assert durations.order(list(secs), secs.__getitem__, lambda it: None, 1) == ["y", "w", "x", "z"]


def test_merge_keeps_the_longest_figure_of_each_test_above_the_threshold(tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "1.jsonl").write_text("\n".join(json.dumps(r) for r in [
        {"id": "tests/a.py::t", "cpu_s": 2.0, "wall_s": 3.0}, {"id": "tests/a.py::u", "cpu_s": 0.01, "wall_s": 1}]))
    (rec / "2.jsonl").write_text(json.dumps({"id": "tests/a.py::t", "cpu_s": 2.5, "wall_s": 2.0}) + "\n")
    out = tmp_path / "durations.json"
    assert durations.merge(rec, out, "note") == {"tests/a.py::t": 2.5}
    assert durations.load(out) == {"tests/a.py::t": 2.5}
    assert json.loads(out.read_text())["recorded"] == "note"


def test_a_bad_file_says_how_to_record_it_again(tmp_path):
    bad = tmp_path / "durations.json"
    bad.write_text(json.dumps({"tests": {"tests/a.py::t": -1}}))
    with pytest.raises(ValueError, match="record it again"):
        durations.load(bad)
    assert durations.load(tmp_path / "absent.json") == {}
