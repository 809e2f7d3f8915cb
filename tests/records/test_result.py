"""The one line that ends a flight (offboard/records/result.py)."""

from __future__ import annotations

import math

from offboard.records.log import RunStats
from offboard.records.result import result_line


def _summary(**kw):
    st = RunStats()
    for i in range(251):
        st.cycle(i / 250.0, i / 250.0)
    st.missed = 2
    st.hover_error(0.3, 0.0, 0.5)
    st.hover_error(0.1, 0.0, 0.2)
    st.extra.update(csv="logs/f.csv", tlog="logs/f.tlog")
    doc = st.summary()
    doc.update(kw)
    return doc


def test_outcome_figures_and_files():
    line = result_line("ok", 0, _summary(), "out/s.json")
    assert line.startswith("result: ok (exit code 0); ")
    rms = math.sqrt((0.09 + 0.01) / 2)
    assert f"position error 0.30 m max / {rms:.2f} m rms (estimate), 0.50 / " in line
    assert "loop 250.0 Hz (vehicle time), 251 control steps, 2 missed cycles" in line
    assert line.endswith("; CSV logs/f.csv, .tlog logs/f.tlog, summary out/s.json")
    assert "\n" not in line


def test_nothing_flown_and_nothing_written():
    line = result_line("error", 1, RunStats().summary(), None)
    assert line == "result: error (exit code 1); no control step; no log written"


def test_kinds_have_words_and_non_finite_figures_are_left_out():
    doc = _summary(position_error_max_m=float("nan"), loop_rate_hz_vehicle=None, tlog=None)
    line = result_line("timeout", 3, doc, None)
    assert line.startswith("result: timed out (exit code 3); loop rate unknown, 251 control steps")
    assert "position error" not in line and "nan" not in line and ".tlog" not in line


def test_control_steps_are_the_recorded_ones_when_the_summary_has_them():
    line = result_line("ok", 0, _summary(control_steps=200), None)
    assert "200 control steps" in line and "251" not in line
