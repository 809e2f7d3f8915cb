"""``offboard sweep`` (offboard.cli.sweep): a run with its table and plot, resuming, and errors that say what to do."""

from __future__ import annotations

import csv

import pytest

from offboard.cli.main import main as offboard_main
from offboard.cli.sweep import main


def test_a_small_grid_writes_the_table_and_a_heat_map(tmp_path, capsys):
    out = tmp_path / "s"
    args = ["fig6", "--grid", "desired.mass=0.5,1", "--grid", "desired.damping_thrust=log:5:20:3", "--set",
            "duration=0.3", "--executor", "local", "--out", str(out), "--plot", "max_penetration"]
    assert main(args) == 0
    text = capsys.readouterr()
    assert "6 cases: 6 ok, 0 failed, 0 invalid, 0 already done" in text.out
    assert "cases 100%" in text.err  # the progress bar
    png = out / "max_penetration.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["desired.damping_thrust"]) for r in rows[:3]] == pytest.approx([5.0, 10.0, 20.0])
    assert offboard_main(["sweep", *args]) == 0  # through the offboard command: all six resumed
    assert "6 already done; 0 run" in capsys.readouterr().out


@pytest.mark.parametrize(("args", "words"), [
    (["fig6"], "at least one --grid"),
    (["fig6", "--grid", "desired.mass"], "NAME=SPEC"),
    (["fig6", "--grid", "desired.mas=1", "--executor", "local"], "'mas' is not a key of \\[desired\\]"),
    (["nofig", "--grid", "desired.mass=1", "--executor", "local"], "scenario file .*nofig.toml not found"),
    (["flight", "--grid", "desired.mass=1"], "needs --task-file"),
    (["fig6", "--grid", "desired.mass=1", "--world", "w.toml"], "--world is for flight sweeps"),
    (["fig6", "--grid", "desired.mass=lin:1:2:50", "--grid", "desired.damping_thrust=lin:1:2:50",
      "--max-cases", "100", "--executor", "local"], "2500 cases, more than the cap of 100"),
    (["fig6", "--grid", "desired.mass=1", "--executor", "local", "--address", "auto"], "use it with --executor ray"),
    (["fig6", "--grid", "seed=1.5"], "seed takes integers"),
])
def test_errors_say_what_to_change(args, words, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "offboard sweep: error:" in err
    assert __import__("re").search(words, err), err


def test_a_plot_of_an_unknown_metric_lists_the_metrics(tmp_path, capsys):
    assert main(["fig6", "--grid", "desired.mass=0.5,1", "--set", "duration=0.2", "--executor", "local", "--out",
                 str(tmp_path), "--plot", "max_penetrashun", "--no-progress"]) == 2
    assert "its metrics: max_penetration, final_penetration" in capsys.readouterr().err


@pytest.mark.parametrize("design", [
    ["--random", "5", "--seed", "4", "--grid", "desired.mass=log:0.3:3", "--grid", "desired.damping_thrust=lin:2:50"],
    ["--grid", "desired.mass=0.5,1,2", "--grid", "known_wrench=true,false"],  # lines: one per known_wrench
])
def test_random_designs_and_single_inputs_plot_too(design, tmp_path, capsys):
    assert main([*design, "fig6", "--set", "duration=0.2", "--executor", "local", "--out", str(tmp_path),
                 "--plot", "min_pitch", "--no-progress"]) == 0
    assert (tmp_path / "min_pitch.png").stat().st_size > 10_000
    with (tmp_path / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    if "--random" in design:
        assert len(rows) == 5 and all(0.3 <= float(r["desired.mass"]) <= 3 for r in rows)
        assert len({r["desired.mass"] for r in rows}) == 5
    else:
        assert [r["known_wrench"] for r in rows] == ["True", "False"] * 3
