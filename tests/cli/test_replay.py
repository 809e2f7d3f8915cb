"""``offboard replay``: a real flight's .tlog (the app against the emulator) replayed through the control cycle.

One short hover is flown for the whole module (``--task hover --arm --duration 1`` at ``--speedup 3``, ~5 s); the
replays read its .tlog. The bad-input cases need no flight.
"""

from __future__ import annotations

import asyncio
import csv
import re
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.cli import replay as replay_cli
from offboard.cli.main import main as offboard_main
from offboard.records.log import TlogWriter

FLIGHT = ["--task", "hover", "--duration", "1"]
ROTATION = ("tau_bar_x", "tau_bar_y", "tau_bar_z", "sp_0", "sp_1", "sp_2")
TRANSLATION = ("x", "y", "z", "vx", "vy", "vz", "target_z", "rho", "z_rho", "sp_3", "phase")


async def _fly(log_dir: Path) -> dict[str, Any]:
    from tests.e2e.harness import app_for, start_vehicle

    async with start_vehicle() as emu:
        app = app_for(["--connect", emu.api_url, *FLIGHT, "--arm"], log_dir)
        code = await app.run()
    assert code == 0, app.stats.exit_reason
    return {"tlog": Path(app.stats.extra["tlog"]), "csv": Path(app.stats.extra["csv"]), "sent": app.stats.sent,
            "cycles": app.stats.cycles}


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return asyncio.run(_fly(tmp_path_factory.mktemp("flight")))


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


@pytest.mark.e2e
def test_replay_with_the_flights_own_body_gives_every_recorded_setpoint(flight, tmp_path, capsys) -> None:
    code = offboard_main(["replay", str(flight["tlog"]), *FLIGHT, "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    n = flight["sent"]
    assert n > 1000
    assert f"{flight['cycles']} cycles, {n} setpoints" in out
    assert f"{n} of {n} setpoints equal the recorded ones (float32)" in out
    # independent of the replay's own comparison: the CSV is the one the flight wrote, but for the latency
    got, want = _rows(tmp_path / f"{flight['tlog'].stem}-replay.csv"), _rows(flight["csv"])
    assert len(got) == len(want) > 500
    assert [{k: v for k, v in r.items() if k != "latency_ms"} for r in got] == \
        [{k: v for k, v in r.items() if k != "latency_ms"} for r in want]
    if replay_cli._matplotlib_available():
        assert (tmp_path / f"{flight['tlog'].stem}-replay.png").stat().st_size > 10_000


@pytest.mark.e2e
def test_replay_with_another_desired_inertia_changes_only_the_rotational_channel(flight, tmp_path, capsys,
                                                                                 monkeypatch) -> None:
    monkeypatch.setattr(replay_cli, "_matplotlib_available", lambda: False)  # without the plot extra
    csv_path = tmp_path / "other.csv"
    # N = 0.3 I: a lighter body than the flight's (1 I). A slower one (N = 3 I at K_P = 16) would also slow the
    # horizontal position loop (PositionGains.attitude_ratio) and so change the thrust too.
    code = replay_cli.main([str(flight["tlog"]), *FLIGHT, "--desired-inertia", "0.3,0.3,0.3", "--csv",
                            str(csv_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    n = flight["sent"]
    m = re.search(r"(\d+) of (\d+) setpoints equal the recorded ones", out)
    assert m is not None and int(m.group(2)) == n and int(m.group(1)) < n  # the neutral ones are still equal
    assert "pip install 'idapbc-offboard[plot]'" in out and not csv_path.with_suffix(".png").exists()
    got, want = _rows(csv_path), _rows(flight["csv"])
    assert len(got) == len(want)
    for col in ROTATION:  # N enters the attitude law only (N <= 1 I): torques and body-rate setpoints
        assert sum(a[col] != b[col] for a, b in zip(got, want, strict=True)) > 0.9 * len(want), col
    for col in TRANSLATION:  # the translational channel (thrust, position) is the same
        assert [a[col] for a in got] == [b[col] for b in want], col


def _tlog(path: Path, msgs: list[tuple[int, int, Any]]) -> Path:
    """A .tlog of ``(sysid, compid, message)`` frames, 10 ms apart."""
    t = [1.8e9]

    def clock() -> float:
        t[0] += 0.01
        return t[0]

    w = TlogWriter(path, wall_clock=clock)
    for sysid, compid, msg in msgs:
        w.write(bytes(msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid))))
    w.close()
    return path


def _heartbeat(kind: int, autopilot: int) -> Any:
    return mavlink.MAVLink_heartbeat_message(kind, autopilot, 0, 0, mavlink.MAV_STATE_STANDBY, 3)


def _attitude(ms: int) -> Any:
    return mavlink.MAVLink_attitude_message(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(("case", "message"), [
    ("missing", "no such file"),
    ("text", "not a .tlog"),
    ("empty", "not a .tlog"),
    ("no_autopilot", "no HEARTBEAT of an autopilot"),
    ("no_setpoints", "no setpoint (SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET) from the app"),
    ("bad_config", "invalid configuration"),
])
def test_bad_input_is_refused_with_a_message(case, message, tmp_path, capsys) -> None:
    path = tmp_path / "flight.tlog"
    extra: list[str] = []
    app_hb = (1, 191, _heartbeat(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID))
    px4_hb = (1, 1, _heartbeat(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4))
    if case == "text":
        path.write_text("time,x,y\n0,1,2\n" * 20)
    elif case == "empty":
        path.write_bytes(b"")
    elif case == "no_autopilot":
        _tlog(path, [app_hb, (1, 1, _attitude(10)), app_hb])
    elif case in ("no_setpoints", "bad_config"):
        _tlog(path, [px4_hb, app_hb, *((1, 1, _attitude(10 * i)) for i in range(1, 20)), px4_hb])
        if case == "bad_config":
            extra = ["--desired-mass", "-1"]
    code = replay_cli.main([str(path), "--no-plot", "--out", str(tmp_path), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "Traceback" not in err
    assert not list(tmp_path.glob("*-replay.csv"))
