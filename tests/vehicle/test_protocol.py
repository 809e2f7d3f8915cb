"""Vehicle personalities (modes, exits) and the log writers (tlog readable by pymavlink, CSV, summary, status)."""

from __future__ import annotations

import csv
import json
import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common

from offboard.records.log import CSV_COLUMNS, RunStats, StepLog, TlogWriter, status_line
from offboard.vehicle.personality import ARDUPILOT, PX4, VehicleError, personality_from_heartbeat


def test_personality_from_heartbeat():
    assert personality_from_heartbeat(12) is PX4
    assert personality_from_heartbeat(3) is ARDUPILOT
    assert personality_from_heartbeat(0, forced="px4") is PX4
    with pytest.raises(VehicleError, match="neither PX4"):
        personality_from_heartbeat(8)


def test_px4_modes_and_set_mode_parameters():
    assert PX4.offboard_mode == 393216  # main 6 << 16
    assert PX4.mode_value("AUTO.LOITER") == 50593792
    assert PX4.mode_name(393216) == "OFFBOARD"
    assert PX4.set_mode_params(50593792) == (1.0, 4.0, 3.0)  # custom, main 4, sub 3 (Hold)


def test_ardupilot_modes_and_exits_never_loiter():
    assert ARDUPILOT.offboard_mode == 20  # GUIDED_NOGPS
    assert ARDUPILOT.set_mode_params(17) == (1.0, 17.0, 0.0)
    for exit_mode in ("auto", "hold", "brake", "brake-land", "land"):
        assert "LOITER" not in ARDUPILOT.exit_modes(exit_mode)
    assert ARDUPILOT.exit_modes("auto") == ["BRAKE", "LAND"]
    assert PX4.exit_modes("auto") == ["AUTO.LOITER"]


def test_tlog_is_readable_by_pymavlink(tmp_path):
    mav = common.MAVLink(None, srcSystem=1, srcComponent=191)
    w = TlogWriter(tmp_path / "x.tlog", wall_clock=iter([100.0, 100.5]).__next__)
    w.write(bytes(mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav)))
    w.write(bytes(mav.set_attitude_target_encode(10, 1, 1, 128, [1, 0, 0, 0], 0.1, -0.2, 0.3, 0.49).pack(mav)))
    w.close()
    m = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    a = m.recv_match()
    b = m.recv_match()
    assert a.get_type() == "HEARTBEAT" and a._timestamp == pytest.approx(100.0)
    assert b.get_type() == "SET_ATTITUDE_TARGET" and b.thrust == pytest.approx(0.49) and b._timestamp == 100.5
    assert m.recv_match() is None


def test_step_log_and_summary(tmp_path):
    log = StepLog(tmp_path / "x.csv")
    log.write([0.5] * len(CSV_COLUMNS))
    log.close()
    rows = list(csv.DictReader((tmp_path / "x.csv").open()))
    assert list(rows[0]) == list(CSV_COLUMNS) and float(rows[0]["rho"]) == 0.5
    s = RunStats()
    for k in range(101):
        s.cycle(k * 0.004, k * 0.001)
        s.latencies_ms.append(0.1 + 0.001 * k)
    s.hover_error(0.03, math.radians(1.0), 0.04)
    s.exit_reason = "done"
    s.write_json(tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["loop_rate_hz_vehicle"] == pytest.approx(250.0)
    assert doc["loop_rate_hz_wall"] == pytest.approx(1000.0)
    assert doc["latency_ms_p50"] == pytest.approx(0.15)
    assert doc["yaw_error_max_deg"] == pytest.approx(1.0)
    assert doc["truth_error_max_m"] == 0.04 and doc["exit_reason"] == "done"


def test_status_line():
    line = status_line(249.7, 0.21, "OFFBOARD", "hold", 12.5, 0.013)
    assert "249.7 Hz" in line and "OFFBOARD" in line and "H_d" in line and "0.01 m" in line
    assert "-" in status_line(None, math.nan, "-", "x", None, None)
