"""The one test that starts Ray (a local Ray with two workers; Ray's start costs seconds): a small fig6 sweep with a
failing case on it gives the table the in-process executor gives, a Ray the process already runs is used as a
cluster and its workers' version is checked (refused when the driver's differs); and the comparison itself."""

from __future__ import annotations

import csv
import io

import pytest

from offboard.sweep import executor
from offboard.sweep.design import parse_axis
from offboard.sweep.engine import plan, run_sweep
from offboard.sweep.executor import Executor, compare_identities, local_ray
from offboard.sweep.table import SweepError
from sim.sweep_scenario import ScenarioRunner

pytestmark = pytest.mark.wall_time("a local Ray's processes start and answer in wall time")


def _rows(path):
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_sweep_on_a_local_ray_with_two_workers_equals_the_local_one(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    runner = ScenarioRunner("fig6")
    p = plan(runner, [parse_axis("desired.mass=0.004,0.5,1,2")], fixed={"duration": 0.5})
    local_sum, _ = run_sweep(runner, p, tmp_path / "local", Executor("local"), stream=io.StringIO())
    with local_ray(2) as ray:
        assert ray.cluster_resources()["CPU"] == 2
        # A Ray this process runs is used as a cluster: every node's version checked, then the sweep on it.
        ray_sum, _ = run_sweep(runner, p, tmp_path / "ray", Executor("ray", workers=2), stream=io.StringIO())
        assert ray.is_initialized()  # left running: not the sweep's own
        monkeypatch.setattr(executor, "package_version", lambda: "9.9.9")  # the driver only: the workers import theirs
        with pytest.raises(SweepError, match=r"runs version 0\.1\.0 .*this is version 9\.9\.9"):
            run_sweep(runner, p, tmp_path / "other", Executor("ray", workers=2), stream=io.StringIO())
    assert (ray_sum.ok, ray_sum.failed) == (local_sum.ok, local_sum.failed) == (3, 1)
    drop = {"wall_s"}
    a, b = _rows(tmp_path / "ray" / "results.csv"), _rows(tmp_path / "local" / "results.csv")
    assert [{k: v for k, v in r.items() if k not in drop} for r in a] == \
        [{k: v for k, v in r.items() if k not in drop} for r in b]
    assert a[0]["status"] == "error" and "diverged" in a[0]["error"]


def test_the_identity_comparison():
    ours = ("0.1.0", "abc")
    compare_identities({ours}, ours, "ray://head:10001")
    with pytest.raises(SweepError, match=r"runs version 0\.0\.9 \(sources abc\); this is version 0\.1\.0"):
        compare_identities({("0.0.9", "abc")}, ours, "ray://head:10001")
    with pytest.raises(SweepError, match="sources def"):
        compare_identities({ours, ("0.1.0", "def")}, ours, "auto")
