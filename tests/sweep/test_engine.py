"""A sweep from design to table (offboard.sweep.engine) with the scenario runner (sim.sweep_scenario), in this
process: validation before running, invalid cases listed and skipped, errors recorded, resuming, refusals."""

from __future__ import annotations

import csv
import io
import json
import math

import pytest

from offboard.config.paths import config_dir
from offboard.sweep import engine, table
from offboard.sweep.case import CaseOutcome
from offboard.sweep.design import parse_axis
from offboard.sweep.engine import plan, run_sweep
from offboard.sweep.executor import Executor, _run_task, chunks_of
from offboard.sweep.table import SweepError, parse_cell
from sim.scenarios import load_scenario, run_case
from sim.sweep_scenario import ScenarioRunner

SHORT = {"duration": 0.3}


def _rows(path):
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _sweep(runner, grid, out, **kw):
    p = plan(runner, [parse_axis(g) for g in grid], fixed=kw.pop("fixed", SHORT), **kw)
    return run_sweep(runner, p, out, Executor("local"), stream=io.StringIO())


def test_a_grid_runs_validated_cases_and_tables_every_input_and_metric(tmp_path):
    runner = ScenarioRunner("fig6")
    # N = 60 I breaks K_R_bar - k_d N > 0 (eq. 36) with K_R_bar = 50 I: refused before anything runs
    p = plan(runner, [parse_axis("desired.mass=0.5,1"), parse_axis("desired.inertia=1.0,60.0")], fixed=SHORT)
    assert len(p.cases) == 2 and len(p.invalid) == 2 and all("eq. 36" in why for _, why in p.invalid)
    err = io.StringIO()
    summary, _ = run_sweep(runner, p, tmp_path / "s", Executor("local"), stream=err)
    assert (summary.total, summary.ok, summary.invalid, summary.failed) == (4, 2, 2, 0)
    assert err.getvalue().count("invalid, skipped") == 2
    rows = _rows(tmp_path / "s" / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "invalid", "ok", "invalid"]
    assert rows[0]["desired.mass"] == "0.5" and rows[0]["desired.inertia"] == "1.0"
    assert rows[0]["kind"] == "scenario:fig6" and rows[0]["version"] == "0.1.0" and rows[0]["git_commit"]
    doc = json.loads(rows[2]["inputs_json"])
    assert doc["desired"]["mass"] == 1 and doc["duration"] == 0.3 and doc["contact"]["stiffness"] == 2000.0
    # the row's metrics are the single-case runner's for the same inputs
    ref = run_case(load_scenario(doc), 0).metrics
    assert set(ref) <= set(rows[2])
    for k, v in ref.items():
        got = parse_cell(rows[2][k])
        assert got == v or (isinstance(v, float) and math.isclose(got, v, rel_tol=1e-9, abs_tol=1e-12)), k
    meta = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert meta["inputs"] == ["desired.mass", "desired.inertia"] and "max_penetration" in meta["metrics"]


def test_a_failing_case_is_recorded_and_the_sweep_goes_on(tmp_path):
    summary, _ = _sweep(ScenarioRunner("fig6"), ["desired.mass=0.004,0.5"], tmp_path / "s")
    assert (summary.ok, summary.failed) == (1, 1)
    bad, good = _rows(tmp_path / "s" / "results.csv")
    assert bad["status"] == "error" and "diverged" in bad["error"] and bad["max_penetration"] == ""
    assert good["status"] == "ok" and float(good["max_penetration"]) > 0
    runner = ScenarioRunner("fig6")
    p = plan(runner, [parse_axis("desired.mass=0.004,0.5")], fixed=SHORT)
    again, _ = run_sweep(runner, p, tmp_path / "s", Executor("local"), stream=io.StringIO(), retry_failed=True)
    assert (again.ran, again.resumed, again.failed) == (1, 1, 1)  # only the failed one, and it fails the same way
    assert _rows(tmp_path / "s" / "results.csv")[0]["error"] == bad["error"]


def test_resuming_runs_only_the_new_cases_and_refuses_another_sweep(tmp_path, monkeypatch):
    out = tmp_path / "s"
    runner = ScenarioRunner("fig6")
    first, _ = _sweep(runner, ["desired.mass=0.5,1"], out)
    assert first.ran == 2
    before = {r["key"]: r for r in _rows(out / "results.csv")}
    again, _ = _sweep(runner, ["desired.mass=0.5,1,2"], out)
    assert (again.ran, again.resumed, again.ok) == (1, 2, 1)
    after = {r["key"]: r for r in _rows(out / "results.csv")}
    assert len(after) == 3 and all(after[k] == v for k, v in before.items())  # the old rows are kept as they were
    with pytest.raises(SweepError, match="holds a sweep of scenario:fig6, not scenario:fig3"):
        _sweep(ScenarioRunner("fig3"), ["desired.mass=0.5"], out)
    monkeypatch.setattr(engine, "package_version", lambda: "9.9.9")
    with pytest.raises(SweepError, match=r"made by version 0\.1\.0 .* this is 9\.9\.9"):
        _sweep(runner, ["desired.mass=0.5"], out)


def test_the_same_inputs_give_the_same_keys_and_results(tmp_path):
    runner = ScenarioRunner("fig6")
    _sweep(runner, ["desired.damping_thrust=5,10"], tmp_path / "a")
    _sweep(ScenarioRunner("fig6", batch=False), ["desired.damping_thrust=5,10"], tmp_path / "b")
    a, b = _rows(tmp_path / "a" / "results.csv"), _rows(tmp_path / "b" / "results.csv")
    assert [r["key"] for r in a] == [r["key"] for r in b]
    for ra, rb in zip(a, b, strict=True):  # batched and one by one
        assert ra["max_penetration"] == rb["max_penetration"] and ra["contact_losses"] == rb["contact_losses"]


def test_refusals_before_running(tmp_path):
    runner = ScenarioRunner("fig6")
    axes = [parse_axis("desired.mass=lin:0.5:2:20"), parse_axis("desired.damping_thrust=lin:5:10:20")]
    with pytest.raises(SweepError, match="400 cases, more than the cap of 100: add --yes"):
        plan(runner, axes, max_cases=100)
    assert len(plan(runner, axes, max_cases=100, yes=True, fixed=SHORT).cases) == 400
    with pytest.raises(SweepError, match="1 of 2 cases are invalid"):
        plan(runner, [parse_axis("desired.inertia=1.0,60.0")], strict=True)
    with pytest.raises(SweepError, match="'mas' is not a key of \\[desired\\]"):
        plan(runner, [parse_axis("desired.mas=1")])
    with pytest.raises(SweepError, match="same case twice"):
        plan(runner, [parse_axis("desired.mass=1.0,1.0")])


def test_the_scenario_document_is_one_case_of_the_file():
    r = ScenarioRunner("fig6", case=6)  # the file's sixth [[case]] (counted from 1): wrench unknown, N = 0.1 I
    doc = r.base()
    assert doc["known_wrench"] is False and doc["desired"]["inertia"] == [0.1, 0.1, 0.1]
    assert doc["case"][0]["label"].startswith("swept from [[case]] #6 (")
    assert ScenarioRunner("fig6").base()["case"][0]["label"].startswith("swept from [[case]] #1 (")  # the default
    with pytest.raises(ValueError, match=r"--case 0 not in 1\.\.8"):
        ScenarioRunner("fig6", case=0)
    assert doc["desired"]["mass"] == 1.0 and len(doc["case"]) == 1
    slide = ScenarioRunner("fig6", desired_file=config_dir() / "desired" / "slide.toml").base()["desired"]
    assert slide["stiffness"] == [16.0, 16.0, 4.0] and slide["z"] == [19.62, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match=r"--case 99 not in 1\.\.8"):
        ScenarioRunner("fig6", case=99)


def test_tasks_split_evenly_and_a_crashing_task_is_recorded():
    cases = list(range(1000))
    sizes = [len(t) for t in chunks_of(cases, 2, 512)]  # type: ignore[arg-type]
    assert sizes == [500, 500]
    assert [len(t) for t in chunks_of(cases[:3], 8, 512)] == [1, 1, 1]  # type: ignore[arg-type]
    assert [len(t) for t in chunks_of(cases[:5], 1, 2)] == [2, 2, 1]  # type: ignore[arg-type]

    class Broken:
        def run(self, cases, progress):
            raise RuntimeError("boom")

    runner = ScenarioRunner("fig6")
    p = plan(runner, [parse_axis("desired.mass=0.5,1")], fixed=SHORT)
    out = _run_task(Broken(), p.cases, lambda f: None)  # type: ignore[arg-type]
    assert [o.status for o in out] == ["error", "error"] and "RuntimeError: boom" in out[0].error
    assert isinstance(out[0], CaseOutcome)


def test_parquet_beside_the_csv_when_pyarrow_is_installed(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    _sweep(ScenarioRunner("fig6"), ["desired.mass=0.5,1"], tmp_path / "s")
    t = pq.read_table(tmp_path / "s" / table.PARQUET_NAME)
    assert t.num_rows == 2 and "max_penetration" in t.column_names


def test_an_integer_where_the_file_has_a_float_is_the_same_case():
    runner = ScenarioRunner("fig6")
    a = plan(runner, [parse_axis("desired.mass=1,2"), parse_axis("desired.damping_rot=[60, 60, 60]")])
    b = plan(runner, [parse_axis("desired.mass=lin:1:2:2"), parse_axis("desired.damping_rot=[60.0, 60.0, 60.0]")])
    assert [c.key for c in a.cases] == [c.key for c in b.cases]
    assert a.cases[0].values == {"desired.mass": 1.0, "desired.damping_rot": [60.0, 60.0, 60.0]}
    assert isinstance(plan(runner, [parse_axis("seed=int:1:2")]).cases[0].seed, int)


def test_case_numbers_count_from_1_as_case_does(tmp_path):
    """The design's case numbers (the table's index, "case N" in messages) start at 1, as --case and offboard
    scenario's [[case]] #N do."""
    runner = ScenarioRunner("fig3")
    p = plan(runner, [parse_axis("desired.mass=0.5,-1,1")], fixed=SHORT)
    assert [c.index for c in p.cases] == [1, 3] and [c.index for c, _ in p.invalid] == [2]
    said = io.StringIO()
    run_sweep(runner, p, tmp_path, Executor("local"), stream=said, show_progress=False)
    assert "invalid, skipped: case 2 (desired.mass=-1.0)" in said.getvalue()
    rows = _rows(tmp_path / "results.csv")
    assert [(r["index"], r["status"]) for r in rows] == [("1", "ok"), ("2", "invalid"), ("3", "ok")]
