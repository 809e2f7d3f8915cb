"""``offboard plot``: the PNG of a real flight against the emulator, the panels, the .tlog on the vehicle clock,
and the refusals (exit 2, no traceback).

One slide against the emulator's ceiling world (``python -m sim --speedup 2``, ~10 s of wall time) gives a real
CSV and .tlog with contact, PX4 mode changes and SERVO_OUTPUT_RAW. The other cases write their logs through
:class:`offboard.records.log.StepLog` and :class:`offboard.records.log.TlogWriter` with pymavlink-encoded frames, on
a clock
chosen so that the expected vehicle times are known exactly.
"""

from __future__ import annotations

import asyncio
import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from offboard.cli.main import main as offboard_main
from offboard.records import plot
from offboard.records.log import CSV_COLUMNS, StepLog, TlogWriter
from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, app_for, start_vehicle

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
WALL0 = 1_797_000_000.0  # Unix time [s] of vehicle time 0 in the synthetic .tlog
SPEEDUP = 2.0  # vehicle seconds per wall second in the synthetic .tlog


# ------------------------------------------------------------------------------------------------- helpers
def png_size(path: Path) -> tuple[int, int]:
    """(width, height) [px] from the PNG signature and IHDR chunk; fails on anything else."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def check_png(path: Path) -> tuple[int, int]:
    w, h = png_size(path)
    assert w >= 800 and h >= 600, (w, h)
    import matplotlib.image

    img = matplotlib.image.imread(str(path))
    assert img.shape[:2] == (h, w)
    assert float(np.std(img[..., :3])) > 0.05  # drawn on, not a blank canvas
    return w, h


def drawn(csv_path: Path, tlog_path: Path | None = None, title: str | None = None):
    """The figure :func:`offboard.records.plot.plot_flight` draws for the CSV (and the .tlog given), without writing
    its PNG: for the tests of panels, titles and lines. Writing the PNG of a 13-panel figure took 1.3–1.8 CPU-s
    beyond drawing it (0.4 CPU-s; measured at load 8 on the 2-core machine); the tests that check a PNG write
    theirs (``plot_flight``, ``offboard plot``)."""
    return plot.build_figure(plot.read_flight_csv(csv_path), None if tlog_path is None else plot.read_tlog(tlog_path),
                             title)


OBS_COLUMNS = CSV_COLUMNS[CSV_COLUMNS.index("obs_fx"):]  # obs_fx … obs_used, ft_fx … ft_tz


def step_row(t: float, phase: str, contact: bool = False) -> dict[str, float | str | int]:
    """One CSV row of a plausible hover (or contact) step at vehicle time ``t`` [s]; no observer, no FT sensor
    (their cells empty, as the app writes them)."""
    row: dict[str, float | str | int] = {c: ("" if c in OBS_COLUMNS else 0.0) for c in CSV_COLUMNS}
    row.update(t=t, phase=phase, z=-1.0 - 0.1 * math.sin(t), vz=-0.1 * math.cos(t), target_z=-1.0,
               pitch=-0.05 * math.sin(2 * t), att_pitch=-0.05, yaw=0.1, att_yaw=0.1, z_rho=9.81,
               rho=9.8 + 0.1 * math.sin(t),
               tau_bar_y=0.01 * math.cos(t), sp_3=0.5, hamiltonian=5.0 + math.sin(t), kinetic=0.1, potential=4.9,
               power_z=0.2, dissipation=0.1, latency_ms=0.3, saturated=int(t > 4.5), in_contact=int(contact))
    if contact:
        row.update(f_ez=3.0, t_ey=-0.6, power_ext=-0.05)
    return row


def write_csv(path: Path, t: np.ndarray, contact_from: float | None = None) -> Path:
    log = StepLog(path)
    for ti in t:
        contact = contact_from is not None and ti >= contact_from
        row = step_row(float(ti), "push" if contact else "hold", contact)
        log.write([row[c] for c in CSV_COLUMNS])
    log.close()
    return path


class Clock:
    """Wall clock [s] for TlogWriter, set to the wall time of a given vehicle time."""

    def __init__(self) -> None:
        self.wall = WALL0

    def at(self, vehicle_t: float) -> None:
        self.wall = WALL0 + vehicle_t / SPEEDUP

    def __call__(self) -> float:
        return self.wall


def write_ardupilot_tlog(path: Path) -> Path:
    """A .tlog of an ArduPilot copter flight from 0 to 10 s vehicle time: ATTITUDE at 50 Hz, HEARTBEATs at 1 Hz
    (STABILIZE disarmed, GUIDED_NOGPS from 2 s, armed from 3 s, BRAKE from 8 s), ACTUATOR_OUTPUT_STATUS at 10 Hz,
    the app's SET_ACTUATOR_CONTROL_TARGET and HEARTBEAT, and a GCS heartbeat (neither is an autopilot's)."""
    from pymavlink.dialects.v20 import common as mavlink2

    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    app = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    clock = Clock()
    tlog = TlogWriter(path, wall_clock=clock)
    for k in range(501):  # every 20 ms of vehicle time
        t = k * 0.02
        clock.at(t)
        tlog.write(ap.attitude_encode(round(t * 1000), 0.0, -0.05, 0.1, 0.0, 0.0, 0.0).pack(ap))
        if k % 5 == 0:
            motors = [0.4 + 0.01 * i if t >= 3.0 else 0.0 for i in range(4)]
            tlog.write(ap.actuator_output_status_encode(round(t * 1e6), 0b1111, motors + [0.0] * 28).pack(ap))
            tlog.write(app.set_actuator_control_target_encode(round(t * 1e6), 0, 1, 1, [0.0] * 8).pack(app))
        if k % 50 == 0:
            mode = 0 if t < 2.0 else (20 if t < 8.0 else 17)  # STABILIZE, GUIDED_NOGPS, BRAKE
            base = 1 | (128 if t >= 3.0 else 0)
            tlog.write(ap.heartbeat_encode(2, 3, base, mode, 4).pack(ap))  # QUADROTOR, ARDUPILOTMEGA
            tlog.write(app.heartbeat_encode(18, 8, 0, 0, 4).pack(app))  # the app: ONBOARD_CONTROLLER, INVALID
            tlog.write(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs))  # a ground station
    tlog.close()
    return path


# --------------------------------------------------------------------------------------- a real flight
@pytest.fixture(scope="module")
def slide_logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(CSV, .tlog) of ``offboard fly --task slide --wrench sensor --arm`` against the emulator's ceiling world."""
    log_dir = tmp_path_factory.mktemp("slide")

    async def fly() -> tuple[Path, Path]:
        async with start_vehicle(*IDEAL, "--world", "tests/e2e/worlds/ceiling.toml") as emu:  # the paper's slide
            app = app_for(["--connect", emu.api_url, "--task", "slide", "--wrench", "sensor", "--arm", *IDEAL_VEHICLE,
                           "--desired", "config/desired/slide.toml"], log_dir)
            code = await app.run()
        assert code == 0, app.stats.exit_reason
        assert app.stats.extra.get("csv") and app.backend.tlog is not None
        return Path(app.stats.extra["csv"]), app.backend.tlog.path

    return asyncio.run(fly())


@pytest.mark.e2e
def test_plot_cli_writes_a_png_beside_a_real_flight(slide_logs, capsys):
    csv_path, tlog_path = slide_logs
    assert tlog_path == csv_path.with_suffix(".tlog")  # the app writes them side by side: found without --tlog
    assert offboard_main(["plot", str(csv_path)]) == 0
    png = csv_path.with_suffix(".png")
    assert capsys.readouterr().out.strip() == str(png)
    w, h = check_png(png)
    assert w >= 1200 and h >= 1200  # 13 panels in a 2-column grid


@pytest.mark.e2e
def test_real_flight_has_every_panel_and_the_autopilot_record(slide_logs):
    """The panels of the real flight's figure (its PNG: test_plot_cli_writes_a_png_beside_a_real_flight)."""
    csv_path, tlog_path = slide_logs
    fig = drawn(csv_path, tlog_path)
    titles = plot.panel_titles(fig)
    assert titles == [
        "timeline: task phases (CSV), autopilot mode and arming (.tlog)",
        "position (world NED) vs target",
        "attitude η vs desired η* (ZYX Euler)",
        "thrust ρ",
        "body torque τ̄ (body FRD)",
        "energy H_d of the desired body",
        "port power (dH_d/dt = power_z + power_ext − dissipation)",
        "setpoints sent (SET_ATTITUDE_TARGET)",
        "loop latency",
        "contact: f_e external force (world NED)",
        "contact: τ_e external torque (body FRD)",
        "port energy over the 2 s in contact ending at t",
        "motor outputs reported by the autopilot (SERVO_OUTPUT_RAW)",
    ]
    flight = plot.read_flight_csv(csv_path)
    assert flight.had_contact and {"push", "slide", "release"} <= set(flight.phase)
    tlog = plot.read_tlog(csv_path.with_suffix(".tlog"))
    assert tlog.notes == []
    # PX4: OFFBOARD then armed before the first control step; AUTO.LOITER (Hold) after the last one
    labels = [m.label for m in tlog.modes]
    assert labels[-3:] == ["OFFBOARD disarmed", "OFFBOARD armed", "LOITER armed"]
    armed = tlog.modes[-2].t
    assert armed <= flight.t[0] + 0.05
    assert flight.t[-1] - 0.05 <= tlog.modes[-1].t <= flight.t[-1] + 1.0
    # the motor outputs, on the same clock: idle (1000 µs) before arming, spinning during the control steps
    assert tlog.motor_labels == ["servo1", "servo2", "servo3", "servo4"]
    before = tlog.motor[tlog.motor_t < armed - 0.2]
    during = tlog.motor[(tlog.motor_t > flight.t[0] + 0.5) & (tlog.motor_t < flight.t[-1])]
    assert before.size and np.all(before == 1000.0)
    # spinning (above the disarmed 1000 µs) at every sample, near hover (~1500 µs) on the whole; the contact's
    # impact and release dip briefly to ~1120 µs in some runs, so no tighter floor than "spinning"
    assert during.size and np.all(during > 1000.0)
    assert 1400.0 < float(np.median(during)) < 1600.0
    assert tlog.span is not None and tlog.span[0] < flight.t[0] and abs(tlog.span[1] - flight.t[-1]) < 1.0


# -------------------------------------------------------------------------------------- synthetic logs
def test_tlog_is_put_on_the_vehicle_clock(tmp_path):
    tlog = plot.read_tlog(write_ardupilot_tlog(tmp_path / "f.tlog"))
    assert [(m.mode, m.armed) for m in tlog.modes] == [
        ("STABILIZE", False), ("GUIDED_NOGPS", False), ("GUIDED_NOGPS", True), ("BRAKE", True)]
    assert [m.t for m in tlog.modes] == pytest.approx([0.0, 2.0, 3.0, 8.0], abs=1e-5)  # not the wall times
    assert tlog.setpoint_type == "SET_ACTUATOR_CONTROL_TARGET"
    assert tlog.motor_source == "ACTUATOR_OUTPUT_STATUS"  # no SERVO_OUTPUT_RAW in this log
    assert tlog.motor_labels == ["actuator1", "actuator2", "actuator3", "actuator4"]
    assert tlog.motor_t == pytest.approx(np.arange(0.0, 10.01, 0.1), abs=1e-5)
    armed = tlog.motor_t > 2.95
    assert tlog.motor[armed] == pytest.approx(np.tile([0.40, 0.41, 0.42, 0.43], (71, 1)))  # 3.0 … 10.0 s
    assert np.all(tlog.motor[~armed] == 0.0)
    assert tlog.span == pytest.approx((0.0, 10.0), abs=1e-5)


def test_no_contact_no_contact_panels_and_actuator_outputs(tmp_path):
    csv_path = write_csv(tmp_path / "f.csv", np.arange(1.0, 9.0, 0.004))
    write_ardupilot_tlog(tmp_path / "f.tlog")
    png, fig = plot.plot_flight(csv_path)
    assert png == tmp_path / "f.png"
    titles = plot.panel_titles(fig)
    assert not [s for s in titles if s.startswith("contact")]
    assert titles[0] == "timeline: task phases (CSV), autopilot mode and arming (.tlog)"
    assert "setpoints sent (SET_ACTUATOR_CONTROL_TARGET)" in titles
    assert titles[-1] == "motor outputs reported by the autopilot (ACTUATOR_OUTPUT_STATUS)"
    assert len(titles) == 10
    # mode-change markers: dashed vertical lines at the vehicle times 2, 3 and 8 s on every time panel
    position = fig.axes[1]
    dashed = sorted(float(ln.get_xdata()[0]) for ln in position.get_lines() if ln.get_linestyle() == "--"
                    and len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1])
    assert dashed == pytest.approx([2.0, 3.0, 8.0], abs=1e-5)
    check_png(png)


def test_contact_without_tlog(tmp_path, capsys):
    csv_path = write_csv(tmp_path / "c.csv", np.arange(0.0, 6.0, 0.01), contact_from=3.0)
    out = tmp_path / "figs" / "deep" / "c.png"
    assert plot.main([str(csv_path), "--out", str(out), "--title", "ceiling push"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    check_png(out)
    fig = drawn(csv_path, title="ceiling push")  # what offboard plot drew (no .tlog beside the CSV)
    assert fig.get_suptitle() == "ceiling push"
    titles = plot.panel_titles(fig)
    assert titles[0] == "timeline: task phases (CSV)"  # no autopilot row without a .tlog
    assert "setpoints sent" in titles  # names unknown without the .tlog
    assert titles[-3:] == ["contact: f_e external force (world NED)", "contact: τ_e external torque (body FRD)",
                           "port energy over the 2 s in contact ending at t"]  # 3 s of contact: 2 s windows fit
    assert not [s for s in titles if s.startswith("motor outputs") or s.startswith("observer")]
    flight = plot.read_flight_csv(csv_path)
    assert flight.phase_changes() == [(0.0, "hold"), (pytest.approx(3.0), "push")]


def write_observer_csv(path: Path, sensor: bool) -> Path:
    """A hover then 4 s of contact from 3 s (0.01 s steps): the estimate f̂_z = 3 (1 − e^{−10 (t − 3)}) N lags the
    sensor's 3 N step; invalid for the first 0.4 s; P_ext = 0.05 W in contact except a 0.2 W burst over 5–5.5 s."""
    log = StepLog(path)
    for ti in np.arange(0.0, 7.0, 0.01):
        t = float(ti)
        contact = t >= 3.0
        row = step_row(t, "push" if contact else "hold", contact)
        est = 3.0 * (1.0 - math.exp(-10.0 * (t - 3.0))) if contact else 0.0
        row.update(obs_fx=0.0, obs_fy=0.0, obs_fz=est, obs_tx=0.0, obs_ty=-0.2 * est, obs_tz=0.0,
                   obs_valid=int(t >= 0.4), obs_used=int(t >= 0.4))
        if sensor:
            row.update(ft_fx=0.0, ft_fy=0.0, ft_fz=3.0 if contact else 0.0, ft_tx=0.0,
                       ft_ty=-0.6 if contact else 0.0, ft_tz=0.0)
        if contact:
            row["power_ext"] = 0.2 if 5.0 <= t < 5.5 else 0.05
        log.write([row[c] for c in CSV_COLUMNS])
    log.close()
    return path


@pytest.mark.parametrize("sensor", [True, False])
def test_observer_estimate_beside_the_sensor_and_port_energy(tmp_path, sensor):
    csv_path = write_observer_csv(tmp_path / "o.csv", sensor)
    png, fig = plot.plot_flight(csv_path)
    check_png(png)
    titles = plot.panel_titles(fig)
    vs = " vs FT sensor at the CoG (dashed)" if sensor else ""
    assert titles[-5:] == [
        "contact: f_e external force (world NED)",
        "contact: τ_e external torque (body FRD)",
        f"observer: f̂_e estimate (world NED){vs}",
        f"observer: τ̂_e estimate (body FRD){vs}",
        "port energy over the 2 s in contact ending at t",
    ]
    axes = {ax.get_title(loc="left"): ax for ax in fig.axes}
    force = axes[f"observer: f̂_e estimate (world NED){vs}"]
    labels = [ln.get_label() for ln in force.get_lines()]
    assert labels[:6 if sensor else 3] == (["f̂_e_x", "FT x", "f̂_e_y", "FT y", "f̂_e_z", "FT z"] if sensor
                                          else ["f̂_e_x", "f̂_e_y", "f̂_e_z"])
    z = force.get_lines()[labels.index("f̂_e_z")]
    assert float(np.max(z.get_ydata())) == pytest.approx(3.0, abs=1e-3)
    # the largest window holds the burst: 0.5 s at 0.2 W + 1.5 s at 0.05 W = 0.175 J
    energy = axes["port energy over the 2 s in contact ending at t"]
    marker = [ln for ln in energy.get_lines() if ln.get_label().startswith("max ∫P_ext")]
    assert len(marker) == 1 and marker[0].get_label() == "max ∫P_ext = 0.1750 J"
    assert 5.5 - 1e-6 <= float(marker[0].get_xdata()[0]) <= 7.0 + 1e-6  # at the window's end


def test_no_observer_panels_without_the_estimate(tmp_path):
    csv_path = write_csv(tmp_path / "s.csv", np.arange(0.0, 6.0, 0.01), contact_from=3.0)
    flight = plot.read_flight_csv(csv_path)
    assert not flight.has_observer and not flight.has_sensor
    fig = drawn(csv_path)
    assert not [s for s in plot.panel_titles(fig) if s.startswith("observer")]


def test_no_port_energy_panel_when_no_window_fits_in_contact(tmp_path):
    csv_path = write_csv(tmp_path / "b.csv", np.arange(0.0, 6.0, 0.01), contact_from=4.5)  # 1.5 s of contact
    fig = drawn(csv_path)
    titles = plot.panel_titles(fig)
    assert titles[-1] == "contact: τ_e external torque (body FRD)"
    assert "port energy over the 2 s in contact ending at t" not in titles


def test_default_title_says_duration_steps_and_contact(tmp_path):
    csv_path = write_csv(tmp_path / "c.csv", np.arange(0.0, 6.0, 0.01), contact_from=3.0)
    fig = drawn(csv_path)
    assert fig.get_suptitle() == "c.csv: 6.0 s, 600 control steps, contact 3.0 s"


def test_truncated_last_row_is_skipped_with_a_note(tmp_path, capsys):
    csv_path = write_csv(tmp_path / "t.csv", np.arange(0.0, 2.0, 0.01))
    with csv_path.open("a") as fh:
        fh.write("2.0,hold,0,0,-1")  # the app died mid-row
    assert plot.main([str(csv_path)]) == 0
    assert "skipped 1 incomplete row" in capsys.readouterr().err
    assert len(plot.read_flight_csv(csv_path)) == 200


def test_unreadable_tlog_still_plots_the_csv(tmp_path, capsys):
    csv_path = write_csv(tmp_path / "g.csv", np.arange(0.0, 2.0, 0.01))
    garbage = tmp_path / "g.tlog"
    garbage.write_bytes(bytes(range(256)) * 8)
    png, fig = plot.plot_flight(csv_path)
    assert "no MAVLink frame could be decoded" in capsys.readouterr().err
    assert plot.panel_titles(fig)[0] == "timeline: task phases (CSV)"
    check_png(png)


def test_yaw_is_unwrapped_and_psi_star_kept_next_to_it():
    yaw = np.array([3.0, 3.1, -3.1, -3.0])  # crosses ±π
    att = np.array([-3.1, -3.1, -3.1, -3.1])
    y, a = plot._yaw_for_plot(yaw, att)
    assert np.all(np.abs(np.diff(y)) < 0.2)
    assert a - y == pytest.approx([(-3.1 - v + math.pi) % (2 * math.pi) - math.pi for v in yaw])


# ------------------------------------------------------------------------------------------- refusals
def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``offboard plot ARGV``: exit code 2, nothing on stdout, one message and no traceback on stderr."""
    assert offboard_main(["plot", *argv]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err.startswith("offboard plot: ") and "Traceback" not in cap.err
    return cap.err


def test_missing_csv(tmp_path, capsys):
    err = refused([str(tmp_path / "nope.csv")], capsys)
    assert "no such file" in err
    assert not (tmp_path / "nope.png").exists()


def test_empty_csv(tmp_path, capsys):
    (tmp_path / "e.csv").write_text("")
    assert "the file is empty" in refused([str(tmp_path / "e.csv")], capsys)
    StepLog(tmp_path / "h.csv").close()  # header only: the flight never reached a control step
    assert "no complete row" in refused([str(tmp_path / "h.csv")], capsys)
    assert not (tmp_path / "e.png").exists() and not (tmp_path / "h.png").exists()


def test_wrong_columns(tmp_path, capsys):
    (tmp_path / "w.csv").write_text("time,altitude\n0,1\n")
    err = refused([str(tmp_path / "w.csv")], capsys)
    assert "missing column(s) t, phase, x, y, z" in err
    cols = [c for c in CSV_COLUMNS if c != "hamiltonian"]
    (tmp_path / "m.csv").write_text(",".join(cols) + "\n" + ",".join("0" for _ in cols) + "\n")
    assert "missing column(s) hamiltonian (" in refused([str(tmp_path / "m.csv")], capsys)


def test_non_numeric_value(tmp_path, capsys):
    csv_path = write_csv(tmp_path / "n.csv", np.arange(0.0, 1.0, 0.1))
    lines = csv_path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[CSV_COLUMNS.index("rho")] = "lots"
    lines[3] = ",".join(cells)
    csv_path.write_text("\n".join(lines) + "\n")
    assert "line 4: column 'rho' is not a number: 'lots'" in refused([str(csv_path)], capsys)


def test_missing_tlog(tmp_path, capsys):
    csv_path = write_csv(tmp_path / "f.csv", np.arange(0.0, 1.0, 0.1))
    assert "no such .tlog file" in refused([str(csv_path), "--tlog", str(tmp_path / "x.tlog")], capsys)
    assert not (tmp_path / "f.png").exists()


def test_matplotlib_missing_says_how_to_install(tmp_path, capsys, monkeypatch):
    csv_path = write_csv(tmp_path / "f.csv", np.arange(0.0, 1.0, 0.1))
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    err = refused([str(csv_path)], capsys)
    assert "pip install 'idapbc-offboard[plot]'" in err
    assert not (tmp_path / "f.png").exists()


def test_unwritable_output(tmp_path, capsys):
    csv_path = write_csv(tmp_path / "f.csv", np.arange(0.0, 1.0, 0.1))
    (tmp_path / "file").write_text("")
    assert "cannot write the PNG" in refused([str(csv_path), "--out", str(tmp_path / "file" / "x.png")], capsys)


def test_event_lines_are_named_and_the_timeline_has_its_time_axis(tmp_path):
    """The dotted phase lines and dashed mode lines are in the timeline's legend; the timeline's time axis has
    its tick labels and its name, as the panels below."""
    csv_path = write_csv(tmp_path / "e.csv", np.arange(1.0, 9.0, 0.004), contact_from=5.0)  # hold, then push
    write_ardupilot_tlog(tmp_path / "e.tlog")
    _, fig = plot.plot_flight(csv_path)
    top = fig.axes[0]
    assert top.get_title(loc="left").startswith("timeline")
    legend = top.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == [plot.PHASE_LINE, plot.MODE_LINE]
    assert top.get_xlabel() == "vehicle time [s]"
    assert any(lbl.get_text() for lbl in top.get_xticklabels())
    lines = {ln.get_label(): ln for ln in top.get_lines()}
    assert lines[plot.PHASE_LINE].get_linestyle() == ":" and lines[plot.PHASE_LINE].get_xdata()[0] == pytest.approx(5.0)
    assert lines[plot.MODE_LINE].get_linestyle() == "--" and lines[plot.MODE_LINE].get_xdata()[0] == pytest.approx(2.0)
