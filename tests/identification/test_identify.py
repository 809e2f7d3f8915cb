"""Tests of `offboard identify --from-tlog` (offboard/identify.py) and the dead-time fit it uses.

The record is a real .tlog (offboard.records.log.TlogWriter, pymavlink-encoded frames from the autopilot and from the
app)
of a vehicle whose rate loop is a known first order plus dead time.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.cli.main import main as cli
from offboard.identification.fit import fit_first_order_delay
from offboard.records.log import TlogWriter

ROOT = Path(__file__).resolve().parents[2]
TRUE = {"roll": (0.05, 0.012), "pitch": (0.05, 0.012), "yaw": (0.3, 0.02)}  # (time constant, delay) [s]


def _response(t, u, tau, delay):
    """Exact first order plus dead time response (fine Euler-free integration on a 0.1 ms grid)."""
    fine = np.arange(t[0], t[-1] + 1e-9, 1e-4)
    idx = np.searchsorted(t, fine - delay, side="right") - 1
    uf = np.where(idx >= 0, u[np.clip(idx, 0, None)], 0.0)
    y = np.zeros_like(fine)
    a = math.exp(-1e-4 / tau)
    for k in range(1, fine.size):
        y[k] = a * y[k - 1] + (1 - a) * uf[k - 1]
    return np.interp(t, fine, y)


def _write_tlog(path: Path, seconds=6.0, rate=250.0) -> None:
    t = np.arange(0.0, seconds, 1.0 / rate)
    sp = {
        "roll": np.where((t > 1.0) & (t < 2.0), 0.3, 0.0) - np.where((t > 3.0) & (t < 3.5), 0.2, 0.0),
        "pitch": np.where((t > 2.2) & (t < 3.0), -0.25, 0.0),
        "yaw": np.where((t > 1.5) & (t < 4.5), 0.5, 0.0),
    }
    meas = {a: _response(t, sp[a], *TRUE[a]) for a in sp}
    fc = _Frames()
    w = TlogWriter(path)
    w.write(fc.ap.heartbeat_encode(2, 12, 1, 0, 3).pack(fc.ap))
    for k, tk in enumerate(t):
        ms = round(tk * 1e3)
        w.write(fc.ap.attitude_encode(ms, 0.0, 0.0, 0.0, meas["roll"][k], meas["pitch"][k],
                                      meas["yaw"][k]).pack(fc.ap))
        if k % 25 == 0:
            w.write(fc.ap.local_position_ned_encode(ms, 0, 0, -2, 0, 0, 0).pack(fc.ap))
        if tk >= 0.2:  # the app streams from 0.2 s on, answering each ATTITUDE with the setpoint for its interval
            w.write(fc.app.set_attitude_target_encode(ms, 1, 1, 128, [1, 0, 0, 0], sp["roll"][k], sp["pitch"][k],
                                                      sp["yaw"][k], 0.49).pack(fc.app))
    w.close()


class _Frames:
    def __init__(self) -> None:
        self.ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.app = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        for m in (self.ap, self.app):
            m.robust_parsing = True


def test_dead_time_fit_recovers_tau_and_delay():
    t = np.arange(0.0, 2.0, 1 / 250)
    u = np.where(t > 0.5, 0.4, 0.0)
    y = _response(t, u, 0.05, 0.012)
    f = fit_first_order_delay(t, u, y, max_delay=0.03, delay_step=0.002)
    assert f.delay == pytest.approx(0.012, abs=0.0021)
    assert f.rise_time_63 == pytest.approx(0.062, rel=0.03)
    assert f.r_squared > 0.999


def test_identify_from_a_tlog_and_write_the_vehicle_file(tmp_path, capsys):
    tlog = tmp_path / "flight.tlog"
    _write_tlog(tlog)
    vehicle = tmp_path / "vehicle.toml"
    shutil.copy(ROOT / "config" / "vehicles" / "quad_x.toml", vehicle)
    assert cli(["identify", "--from-tlog", str(tlog), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["autopilot"] == "px4"
    for axis, (tau, delay) in TRUE.items():
        got = doc["rate_loop"][axis]["rise_time_63_s"]
        assert got == pytest.approx(tau + delay, rel=0.05), axis
    capsys.readouterr()
    assert cli(["identify", "--from-tlog", str(tlog), "--vehicle", str(vehicle), "--write"]) == 0
    # quad_x.toml's PX4 rate-loop gains were measured against the time constants just replaced: said
    assert "gains_px4 = [0.936, 0.941, 0.933] were measured against the time constants" in capsys.readouterr().err
    from offboard.config.airframe import load_airframe

    af = load_airframe(vehicle)
    for i, (tau, delay) in enumerate(TRUE.values()):  # the lag and the dead time, each into its own entry
        assert af.rate_time_constants_px4[i] == pytest.approx(tau, rel=0.1, abs=0.004)
        assert af.rate_dead_times_px4[i] == pytest.approx(delay, abs=0.004)
    assert af.rate_time_constants_ardupilot == (0.029, 0.029, 0.154)  # the other autopilot's values are kept
    assert af.rate_dead_times_ardupilot == (0.03, 0.03, 0.1)
    assert af.max_thrust == 5.0


def test_low_fit_quality_is_not_written(tmp_path, capsys):
    tlog = tmp_path / "flight.tlog"
    _write_tlog(tlog)
    vehicle = tmp_path / "vehicle.toml"
    shutil.copy(ROOT / "config" / "vehicles" / "quad_x.toml", vehicle)
    before = vehicle.read_text()
    assert cli(["identify", "--from-tlog", str(tlog), "--vehicle", str(vehicle), "--write", "--min-r2", "1.01"]) == 1
    assert "not written" in capsys.readouterr().err
    assert vehicle.read_text() == before


def test_bad_records_refused(tmp_path, capsys):
    assert cli(["identify", "--from-tlog", str(tmp_path / "none.tlog")]) == 2
    assert "no such .tlog" in capsys.readouterr().err
    empty = tmp_path / "empty.tlog"
    w = TlogWriter(empty)
    fc = _Frames()
    for k in range(50):
        w.write(fc.ap.attitude_encode(k * 4, 0, 0, 0, 0, 0, 0).pack(fc.ap))
    w.close()
    assert cli(["identify", "--from-tlog", str(empty)]) == 2
    assert "no body-rate setpoints" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------------- step windows
WINDOWS = (("step_roll_1", 1.0, 1.9), ("step_pitch_1", 2.5, 3.4), ("step_yaw_1", 4.0, 7.6))


def _doublet(t, a, b, amp):
    L = (b - a) / 3
    return np.where((t >= a) & (t < a + L), amp, 0.0) - np.where((t >= a + L) & (t < a + 2 * L), amp, 0.0)


def _write_identify_flight(tlog: Path, seconds=8.5, rate=250.0) -> None:
    """A record as the identification task leaves it: doublets inside the CSV's step windows; outside them the
    app's setpoints (here a wobble the vehicle does not follow: another controller's business) must not count."""
    t = np.arange(0.0, seconds, 1.0 / rate)
    clean = {axis: _doublet(t, a, b, amp) for (name, a, b), axis, amp in
             zip(WINDOWS, ("roll", "pitch", "yaw"), (0.5, 0.5, 0.4), strict=True)}
    meas = {a: _response(t, clean[a], *TRUE[a]) for a in clean}
    inside = np.zeros(t.size, bool)
    for _, a, b in WINDOWS:
        inside |= (t >= a) & (t < b)
    sent = {a: np.where(inside, clean[a], 0.3 * np.sin(7.0 * t)) for a in clean}
    fc = _Frames()
    w = TlogWriter(tlog)
    w.write(fc.ap.heartbeat_encode(2, 3, 1, 0, 3).pack(fc.ap))  # ArduPilot
    rows = []
    for k, tk in enumerate(t):
        ms = round(tk * 1e3)
        w.write(fc.ap.attitude_encode(ms, 0.0, 0.0, 0.0, meas["roll"][k], meas["pitch"][k],
                                      meas["yaw"][k]).pack(fc.ap))
        w.write(fc.app.set_attitude_target_encode(ms, 1, 1, 128, [1, 0, 0, 0], sent["roll"][k], sent["pitch"][k],
                                                  sent["yaw"][k], 0.49).pack(fc.app))
        phase = next((n for n, a, b in WINDOWS if a <= tk < b), "hold")
        if phase == "hold" and tk > WINDOWS[0][2]:
            phase = "return_x_1"
        rows.append(f"{ms / 1e3:.3f},{phase},0\n")
    w.close()
    tlog.with_suffix(".csv").write_text("t,phase,x\n" + "".join(rows))


def test_load_step_windows(tmp_path):
    tlog = tmp_path / "f.tlog"
    _write_identify_flight(tlog)
    from offboard.identification.identify import load_step_windows

    got = load_step_windows(tlog.with_suffix(".csv"))
    assert [n for n, _, _ in got] == [n for n, _, _ in WINDOWS]
    for (_, a, b), (_, a2, b2) in zip(got, WINDOWS, strict=True):
        assert a == pytest.approx(a2, abs=0.005) and b == pytest.approx(b2, abs=0.005)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n0,1\n")
    with pytest.raises(ValueError, match="no t and phase columns"):
        load_step_windows(bad)


def test_fit_only_within_the_step_windows(tmp_path, capsys):
    tlog = tmp_path / "flight.tlog"
    _write_identify_flight(tlog)
    assert cli(["identify", "--from-tlog", str(tlog), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["autopilot"] == "ardupilot" and doc["method"] == "step windows"
    for axis, (tau, delay) in TRUE.items():
        f = doc["rate_loop"][axis]
        assert f["windows"] == 1
        assert f["rise_time_63_s"] == pytest.approx(tau + delay, rel=0.05), axis
        assert f["r_squared"] > 0.99
        # the model-free 63 % rise of the first edge of a first order plus dead time is its d + T_r too
        assert f["edge_rise_63_s"] == pytest.approx(tau + delay, abs=0.006), axis
    # the same record without its CSV: the wobble outside the windows spoils the whole-record fit
    tlog.with_suffix(".csv").unlink()
    assert cli(["identify", "--from-tlog", str(tlog), "--json"]) == 0
    whole = json.loads(capsys.readouterr().out)
    assert whole["method"] == "whole record"
    assert min(f["r_squared"] for f in whole["rate_loop"].values()) < 0.8


def test_write_changes_only_the_rate_loop_line(tmp_path):
    from offboard.identification.identify import write_vehicle_rate_loop

    vehicle = tmp_path / "v.toml"
    shutil.copy(ROOT / "config" / "vehicles" / "quad_x.toml", vehicle)
    before = vehicle.read_text().splitlines()
    vals = write_vehicle_rate_loop(vehicle, "ardupilot", {"roll": 0.0331, "yaw": 0.1612}, {"roll": 0.021})
    assert vals == (0.0331, 0.029, 0.1612)  # pitch had no fit: kept
    after = vehicle.read_text().splitlines()
    changed = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(before) == len(after) and changed == [
        ("time_constants_ardupilot = [0.029, 0.029, 0.154]", "time_constants_ardupilot = [0.0331, 0.029, 0.1612]"),
        ("dead_times_ardupilot = [0.03, 0.03, 0.1]", "dead_times_ardupilot = [0.021, 0.03, 0.1]")]
    # an entry that is missing is added to [rate_loop]
    text = "\n".join(line for line in before if not line.startswith("time_constants_px4")) + "\n"
    vehicle.write_text(text)
    with pytest.raises(ValueError, match="every axis needs a fit or an existing value"):
        write_vehicle_rate_loop(vehicle, "px4", {"roll": 0.08})
    assert write_vehicle_rate_loop(vehicle, "px4", {"roll": 0.08, "pitch": 0.081, "yaw": 0.41}) == (0.08, 0.081, 0.41)
    from offboard.config.airframe import load_airframe

    af = load_airframe(vehicle)
    assert af.rate_time_constants_px4 == (0.08, 0.081, 0.41)
    assert af.rate_time_constants_ardupilot == (0.029, 0.029, 0.154)
    assert "# The autopilot's body-rate loop per axis" in vehicle.read_text()
    with pytest.raises(ValueError, match="px4 or ardupilot"):
        write_vehicle_rate_loop(vehicle, "unknown", {"roll": 0.08})


def test_flight_mode_refusals_before_anything_is_sent(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli(["identify"])
    assert e.value.code == 2
    assert "give --connect URL" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli(["identify", "--connect", "udpout://127.0.0.1:9", "--task", "hover"])
    assert "flies --task identify, not --task hover" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli(["identify", "--from-tlog", str(tmp_path / "x.tlog"), "--write"])
    assert "--write needs --vehicle FILE" in capsys.readouterr().err
    # a configuration the app refuses: exit 2, nothing flown (no log written)
    code = cli(["identify", "--connect", "udpout://127.0.0.1:9", "--output", "actuator", "--log-dir",
                str(tmp_path / "logs")])
    assert code == 2
    assert "needs --output rates" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def test_hover_thrust_from_the_first_climb_on_with_the_known_drag():
    """On the ground the thrust lifts nothing: those samples are left out, and the vehicle's drag is used."""
    from offboard.identification.fit import fit_hover_thrust
    from offboard.identification.identify import RateRecord, identify

    dt, g, hover_true, drag = 0.01, 9.81, 0.4905, 0.5
    t = np.arange(0.0, 12.0, dt)
    thrust = np.where(t < 2.0, 0.2 * t / 2.0, hover_true * (1 + 0.15 * np.exp(-(t - 2.0)) * np.cos(2.0 * t)))
    vz = np.zeros_like(t)
    for k in range(1, t.size):
        acc = g - g / hover_true * thrust[k - 1] - drag * vz[k - 1]
        vz[k] = vz[k - 1] + acc * dt if t[k] >= 2.0 else 0.0  # sitting on the ground until 2 s
    sp = np.zeros((t.size, 3))
    sp[t > 5.0, :] = 0.1  # a step on every rate axis, followed at once (not what this test is about)
    rec = RateRecord(t, sp.copy(), sp, thrust, np.ones_like(t), t[::2], vz[::2], "px4")
    _, hover = identify(rec, g, drag_per_mass=drag)
    assert hover is not None
    assert hover.hover_thrust == pytest.approx(hover_true, rel=0.005) and hover.r_squared > 0.95
    whole = fit_hover_thrust(t, thrust, np.ones_like(t), vz, g, drag)  # the ground included
    assert whole.r_squared < hover.r_squared


def test_identify_from_the_recorded_ardupilot_sitl_flight(tmp_path, capsys):
    """``--from-tlog`` on the real ArduPilot Copter SITL flight (tests/data/sitl, gzip'd .tlog and its CSV): the
    figures of docs/realworld.md, dead time and lag per axis, and both written."""
    tlog = ROOT / "tests" / "data" / "sitl" / "ardupilot-identify.tlog.gz"
    vehicle = tmp_path / "vehicle.toml"
    shutil.copy(ROOT / "config" / "vehicles" / "ardupilot_sitl_quad_plus.toml", vehicle)
    assert cli(["identify", "--from-tlog", str(tlog), "--vehicle", str(vehicle), "--write", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["autopilot"] == "ardupilot" and doc["method"] == "step windows"
    f = doc["rate_loop"]
    for axis in ("roll", "pitch"):  # SITL: 0.030 s dead time + 0.029 s lag
        assert f[axis]["delay_s"] == pytest.approx(0.030, rel=0.1), axis
        assert f[axis]["time_constant_s"] == pytest.approx(0.029, rel=0.1), axis
        assert f[axis]["r_squared"] > 0.95
    # yaw: 63 % rise 0.275 s = 0.18 s + 0.09 s (the 0.10 + 0.154 s of the first report sat on the old 0.1 s bound)
    assert f["yaw"]["rise_time_63_s"] == pytest.approx(0.275, rel=0.05)
    assert f["yaw"]["delay_s"] > 0.1
    assert doc["hover_thrust"]["value"] == pytest.approx(0.368, abs=0.005)  # SITL's hover throttle
    from offboard.config.airframe import load_airframe

    af = load_airframe(vehicle)
    assert af.rate_dead_times_ardupilot[0] == pytest.approx(f["roll"]["delay_s"], abs=1e-5)
    assert af.rate_time_constants_ardupilot[2] == pytest.approx(f["yaw"]["time_constant_s"], abs=1e-5)
