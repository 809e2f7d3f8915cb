"""The pieces of ``offboard plot`` below the figure: the panel list, the time span, the .tlog scan's source rule."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from offboard.records import plot
from tests.records.test_plot import write_csv


def test_panel_names_follow_what_the_flight_logged(tmp_path):
    hover = plot.read_flight_csv(write_csv(tmp_path / "h.csv", np.arange(0.0, 3.0, 0.01)))
    base = ["position", "attitude", "thrust", "torque", "energy", "power", "setpoints", "latency"]
    assert plot._panel_names(hover, None, None) == base
    contact = plot.read_flight_csv(write_csv(tmp_path / "c.csv", np.arange(0.0, 6.0, 0.01), contact_from=3.0))
    tl = plot.TlogData(Path("x.tlog"), motor_source="SERVO_OUTPUT_RAW", motor=np.ones((2, 4)))
    assert plot._panel_names(contact, tl, object()) == [*base, "force", "ext_torque", "port_energy", "motors"]


def test_time_range_covers_the_tlog_and_is_never_empty():
    tl = plot.TlogData(Path("x.tlog"), span=(-1.0, 12.0))
    assert plot._time_range(np.array([0.0, 10.0]), tl) == (-1.0, 12.0)
    assert plot._time_range(np.array([2.0, 2.0]), None) == (2.0, 3.0)


def _msg(kind: str, src: tuple[int, int], **fields: float) -> SimpleNamespace:
    return SimpleNamespace(get_type=lambda: kind, get_srcSystem=lambda: src[0], get_srcComponent=lambda: src[1],
                           _timestamp=fields.pop("wall", 1.0), **fields)


def test_scan_keeps_the_first_autopilot_and_counts_setpoints():
    scan = plot._TlogScan(lambda m: "MODE")
    scan.add(_msg("BAD_DATA", (1, 1)))
    scan.add(_msg("ATTITUDE", (1, 1), time_boot_ms=500, wall=0.5))  # before any heartbeat: taken
    scan.add(_msg("HEARTBEAT", (255, 190), autopilot=8, type=6, base_mode=0))  # a GCS: not an autopilot
    scan.add(_msg("HEARTBEAT", (1, 1), autopilot=12, type=2, base_mode=128))
    scan.add(_msg("ATTITUDE", (2, 1), time_boot_ms=900))  # another system: ignored
    scan.add(_msg("SET_ATTITUDE_TARGET", (1, 191)))
    assert scan.frames == 5 and scan.ap == (1, 1)
    assert scan.stamps == [(0.5, pytest.approx(0.5))]
    assert scan.heartbeats == [(1.0, "MODE", True)]
    assert scan.setpoints == {"SET_ATTITUDE_TARGET": 1}
