"""Acceptance (issue #5, in-flight reconfiguration): a ground station changes the desired body in flight.

The emulator (PX4 personality) runs with a GCS link; the app flies a roll step task in its own process; a raw
pymavlink ground station on the GCS link (forwarded to the app, compid 191):

(a) lists and reads the app's parameters (param_count / param_index consistent, by id and by index);
(c) sets invalid values (negative mass, N violating eq. 36, NaN, a read-only IDA_ATT_R): each is echoed unchanged
    with a STATUSTEXT saying why;
(b) sets IDA_MASS = 0.5 kg in hover, then, while the first roll step (N = I, K_P = 16, K̄_R = 8) holds, the inertia
    diagonal N = 3 I with K̄_R = 2√(K_P N) (N first, so that eq. 36 holds after each set), each echoed; at the end
    the heading IDA_ATT_Y.

From the app's CSV: (d) every logged command is the law of the desired body in force at that step, recomputed
offline from the logged state; the first step after each accepted set already uses the new body and the step
before still the old one; (e) the roll step back (after N = 3 I) rises as N η̈ + K̄_R η̇ + K_P (η − η*) = 0 with
N = 3 within 10 %, where the first step (before) matched N = 1.
"""

from __future__ import annotations

import asyncio
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.flight.reconfigure import PARAM_NAMES, DesiredParamTable
from offboard.flight.supervisor import Phase
from offboard.physics import DesiredPhysics, IdaPbcController, VehicleParams
from offboard.physics.rotations import wrap_angle
from offboard.tasks.factory import make_task
from offboard.vehicle.personality import personality_from_heartbeat
from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, Client, app_for, fly_subprocess, read_until, start_vehicle
from tests.e2e.test_steps import measured_rise_time, model_rise_time

pytestmark = pytest.mark.e2e

APP = (1, 191)
REAL32 = 9
KP = (16.0, 16.0, 4.0)
N_NEW = 3.0
KR_OLD = tuple(2.0 * math.sqrt(k) for k in KP)             # critical for N = 1
KR_NEW = tuple(2.0 * math.sqrt(k * N_NEW) for k in KP)     # critical for N = 3
TASK = """[task]
kind = "step"
altitude = 2.0
steps = [[1.0, [0.15, 0.0, 0.0]], [5.0, [0.0, 0.0, 0.0]]]
step_hold = 3.0

[reach]  # the ideal world's raw rule: the steps' rise times assume a vehicle at rest before the first step
tolerance = 0.1
speed = 0.2
filter_time = 0.0
"""
RHO_TOL, TAU_TOL = 2e-4, 2e-5  # N, N m: the CSV keeps 6 significant digits of every input


def _from_app(m: Any) -> bool:
    return m.get_srcSystem() == APP[0] and m.get_srcComponent() == APP[1]


class GroundStation:
    """The raw pymavlink ground station: parameter requests to the app, answers matched by id."""

    def __init__(self, client: Client) -> None:
        self.c = client

    async def set(self, name: str, value: float, refused: bool = False) -> tuple[Any, str]:
        """PARAM_SET; (the PARAM_VALUE echo, the STATUSTEXT reassembled when ``refused``, else "")."""
        def is_text(m: Any) -> bool:
            return m.get_type() == "STATUSTEXT" and _from_app(m)

        echo = self.c.expect(lambda m: m.get_type() == "PARAM_VALUE" and _from_app(m) and m.param_id == name, 30)
        # the last chunk of a sequence (or a single text) holds the terminating NUL: fewer than 50 characters
        end = self.c.expect(lambda m: is_text(m) and (m.id == 0 or len(m.text) < 50), 30) if refused else None
        self.c.send(self.c.mav.param_set_encode(*APP, name.encode(), value, REAL32))
        v = await echo
        if end is None:
            return v, ""
        last = await end
        if last.id == 0:
            return v, last.text
        chunks = sorted((m for m in self.c.messages if is_text(m) and m.id == last.id), key=lambda m: m.chunk_seq)
        return v, "".join(m.text for m in chunks)

    async def refused(self, name: str, value: float, old: float, needle: str) -> str:
        """A set that must be refused: echoed unchanged, with a STATUSTEXT containing ``needle``."""
        v, text = await self.set(name, value, refused=True)
        assert v.param_value == pytest.approx(old, abs=1e-6), f"{name} = {value}: echo {v.param_value}"
        assert needle in text, f"{name} = {value}: {text!r}"
        return text

    async def list_all(self) -> dict[str, Any]:
        got: dict[str, Any] = {}

        def collect(m: Any) -> bool:
            if m.get_type() == "PARAM_VALUE" and _from_app(m):
                got[m.param_id] = m
            return len(got) == len(PARAM_NAMES)

        done = self.c.expect(collect, 30)
        self.c.send(self.c.mav.param_request_list_encode(*APP))
        await done
        return got

    async def read(self, name: str = "", index: int = -1) -> Any:
        fut = self.c.expect(lambda m: m.get_type() == "PARAM_VALUE" and _from_app(m), 30)
        self.c.send(self.c.mav.param_request_read_encode(*APP, name.encode(), index))
        return await fut

    async def until(self, pred, timeout: float = 120.0) -> Any:
        """The first vehicle message (forwarded to the GCS link) satisfying ``pred``."""
        return await self.c.wait(lambda m: m.get_srcComponent() == 1 and pred(m), timeout)


async def _ground_station(gs: GroundStation) -> dict[str, Any]:
    c = gs.c
    c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 4))  # the GCS link is udpin: make ourselves known
    await c.wait(lambda m: m.get_type() == "HEARTBEAT" and _from_app(m), 60)
    rec: dict[str, Any] = {}
    # hovering at 2 m
    await gs.until(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.9 and abs(m.vz) < 0.2)
    # (a) list and read
    listed = await gs.list_all()
    rec["listed"] = listed
    rec["read_id"] = await gs.read("IDA_KT")
    rec["read_index"] = await gs.read("", PARAM_NAMES.index("IDA_N_ZZ"))
    # (c) refused: echoed unchanged with the reason
    rec["refusals"] = [
        await gs.refused("IDA_MASS", -1.0, 1.0, "desired mass m_d"),
        await gs.refused("IDA_N_XX", 20.0, 1.0, "eq. 36"),
        await gs.refused("IDA_KT", math.nan, 2.0, "finite"),
        await gs.refused("IDA_ATT_R", 0.3, listed["IDA_ATT_R"].param_value, "read-only"),
    ]
    # (b) the mass in hover
    rec["mass_echo"] = (await gs.set("IDA_MASS", 0.5))[0].param_value
    # the first roll step (N = 1) has risen and settled: change the inertia before the step back (t0 + 5 s)
    up = await gs.until(lambda m: m.get_type() == "ATTITUDE" and m.roll > 0.1)
    t_up = up.time_boot_ms
    await gs.until(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms >= t_up + 1500)
    echoes = {}
    for name, value in (("IDA_N_XX", N_NEW), ("IDA_N_YY", N_NEW), ("IDA_N_ZZ", N_NEW),
                        ("IDA_KR_R", KR_NEW[0]), ("IDA_KR_P", KR_NEW[1]), ("IDA_KR_Y", KR_NEW[2])):
        echoes[name] = (await gs.set(name, value))[0].param_value
    rec["inertia_echoes"] = echoes
    # the step back (t0 + 5 s) has risen (by about t0 + 6.7 s): turn the heading by 0.3 rad
    await gs.until(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms >= t_up + 5500)
    yaw0 = (await gs.read("IDA_ATT_Y")).param_value
    rec["yaw_target"] = wrap_angle(yaw0 + 0.3)
    rec["yaw_echo"] = (await gs.set("IDA_ATT_Y", rec["yaw_target"]))[0].param_value
    return rec


def _rows(path: Path) -> list[dict[str, float]]:
    out = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            out.append({k: (float(v) if v not in ("", None) and k not in ("phase", "param_set") else v)
                        for k, v in r.items()})
    return out


def _law(desired: DesiredPhysics, r: dict[str, Any]):
    vp = VehicleParams(1.0, (0.025, 0.025, 0.03), 1.0, 9.81)  # config/vehicles/quad_x.toml
    ctrl = IdaPbcController(vp, desired)
    ctrl.set_attitude((r["att_roll"], r["att_pitch"], r["att_yaw"]))
    return ctrl.step((r["x"], r["y"], r["z"]), (r["vx"], r["vy"], r["vz"]), (r["roll"], r["pitch"], r["yaw"]),
                     (r["p"], r["q"], r["r"]), (r["f_ex"], r["f_ey"], r["f_ez"]), (r["t_ex"], r["t_ey"], r["t_ez"]),
                     (r["z_rho"], r["z_tau_r"], r["z_tau_p"], r["z_tau_y"]))


def _error(desired: DesiredPhysics, r: dict[str, Any]) -> tuple[float, float]:
    u = _law(desired, r)
    return abs(u.thrust - r["rho"]), max(abs(a - r[k]) for a, k in zip(u.torque, ("tau_bar_x", "tau_bar_y",
                                                                                   "tau_bar_z"), strict=True))


def _matches(desired: DesiredPhysics, r: dict[str, Any]) -> bool:
    e_rho, e_tau = _error(desired, r)
    return e_rho <= RHO_TOL and e_tau <= TAU_TOL


async def test_ground_station_reshapes_the_body_in_flight(tmp_path):
    task = tmp_path / "roll_steps.toml"
    task.write_text(TASK)
    args = ["--task", "step", "--task-file", str(task), "--arm", "--output", "rates", "--desired-inertia", "1,1,1",
            "--stiffness", ",".join(map(str, KP)), "--damping-rot", ",".join(map(str, KR_OLD)), *IDEAL_VEHICLE]
    async with start_vehicle(*IDEAL, "--gcs", "udpin://127.0.0.1:0") as emu:  # rise-time figures: the ideal world
        client = await Client.open(f"udpout://127.0.0.1:{emu.ready['gcs_local_port']}", sysid=255, compid=190,
                                   keep=True)
        log_dir = tmp_path / "app"
        log_dir.mkdir()
        flight = asyncio.create_task(fly_subprocess(["--connect", emu.api_url, *args], log_dir))
        try:
            rec = await _ground_station(GroundStation(client))
        finally:
            code, summary, err = await flight
            client.close()
    assert code == 0, f"{summary.get('exit_reason')}: {err[-3000:]}"

    # (a) the list is consistent and matches the reads
    listed = rec["listed"]
    assert [listed[n].param_index for n in PARAM_NAMES] == list(range(len(PARAM_NAMES)))
    assert {m.param_count for m in listed.values()} == {len(PARAM_NAMES)}
    assert {m.param_type for m in listed.values()} == {REAL32}
    assert listed["IDA_MASS"].param_value == 1.0 and listed["IDA_KR_R"].param_value == pytest.approx(KR_OLD[0])
    assert (rec["read_id"].param_id, rec["read_id"].param_value) == ("IDA_KT", 2.0)
    assert (rec["read_index"].param_id, rec["read_index"].param_value) == ("IDA_N_ZZ", 1.0)
    # (b) echoes of the accepted sets
    assert rec["mass_echo"] == 0.5
    assert rec["inertia_echoes"] == pytest.approx({"IDA_N_XX": 3.0, "IDA_N_YY": 3.0, "IDA_N_ZZ": 3.0,
                                                   "IDA_KR_R": KR_NEW[0], "IDA_KR_P": KR_NEW[1],
                                                   "IDA_KR_Y": KR_NEW[2]}, rel=1e-6)
    assert rec["yaw_echo"] == pytest.approx(rec["yaw_target"], abs=1e-6)
    sets = summary["param_sets"]
    assert [s["accepted"] for s in sets] == [False] * 4 + [True] * 8
    assert summary["params_final"]["IDA_N_XX"] == 3.0 and summary["params_final"]["IDA_MASS"] == 0.5

    # (d) every logged command is the law in force, recomputed from the logged state
    rows = _rows(Path(summary["csv"]))
    t = np.array([r["t"] for r in rows])
    table = DesiredParamTable(VehicleParams(1.0, (0.025, 0.025, 0.03)),
                              DesiredPhysics(1.0, (1, 1, 1), KP, 2.0, KR_OLD))
    bodies = [(-math.inf, table.desired)]
    for s in sets:
        if s["accepted"] and s["name"] != "IDA_ATT_Y":
            res = table.set(s["name"], s["value"])
            assert res.accepted
            bodies.append((s["first_step_t"], res.desired))
    for s in sets:
        if s["accepted"] and s["name"] != "IDA_ATT_Y":
            i = int(np.argmin(abs(t - s["first_step_t"])))
            assert abs(t[i] - s["first_step_t"]) < 1e-4 and abs(t[i - 1] - s["last_step_t"]) < 1e-4
            # the body after this set (and after any other set that came between the same two steps)
            after = next(d for start, d in reversed(bodies) if start < s["first_step_t"] + 5e-5)
            before = next(d for start, d in reversed(bodies) if start < s["first_step_t"] - 5e-5)
            assert _matches(after, rows[i]), f"{s['name']}: first step after the set {_error(after, rows[i])}"
            assert _matches(before, rows[i - 1]), f"{s['name']}: step before the set {_error(before, rows[i - 1])}"
            if "param_set" in rows[i]:  # the CSV marker column, once offboard/log.py has it
                # in force from row i exactly (the row before may carry the set just before this one)
                assert s["name"] in rows[i]["param_set"].split(";")
                assert s["name"] not in rows[i - 1]["param_set"].split(";")
    starts = np.array([b[0] for b in bodies]) - 5e-5  # the CSV's times have 6 significant digits
    old_law_differs = {1: 0, len(bodies) - 1: 0}  # mass segment vs the start body; final body vs N = I
    for r in rows:
        k = int(np.searchsorted(starts, r["t"], side="right")) - 1
        assert _matches(bodies[k][1], r), f"t = {r['t']}: {_error(bodies[k][1], r)} against body {k}"
        if k == 1 and not _matches(bodies[0][1], r):
            old_law_differs[1] += 1
        if k == len(bodies) - 1 and not _matches(bodies[1][1], r):
            old_law_differs[k] += 1
    # the old law would not have given these commands (so the checks above can fail)
    print(f"rows {len(rows)}, rows where the previous law differs: {old_law_differs}")
    print("refusals:", *rec["refusals"], sep="\n  ")
    assert min(old_law_differs.values()) > 10, old_law_differs

    # (e) the response: the roll step before the change follows N = 1, the step back after it N = 3
    t0 = next(tp for tp, phase in summary["phases"] if phase == "step")
    roll = np.array([r["roll"] for r in rows])
    n_sets = [s["first_step_t"] for s in sets if s["accepted"] and s["name"].startswith("IDA_")
              and s["name"] != "IDA_MASS" and s["name"] != "IDA_ATT_Y"]
    assert t0 + 2.0 < min(n_sets) and max(n_sets) < t0 + 5.0  # while the first step holds
    up = measured_rise_time(t, roll, t0 + 1.0, 0.15)
    back = measured_rise_time(t, roll, t0 + 5.0, -0.15)
    up_model = model_rise_time(1.0, KR_OLD[0], KP[0])
    back_model, back_old = model_rise_time(N_NEW, KR_NEW[0], KP[0]), model_rise_time(1.0, KR_OLD[0], KP[0])
    print(f"roll rise: before {up:.3f} s (N = 1 model {up_model:.3f}, {100 * (up / up_model - 1):+.1f} %); "
          f"after {back:.3f} s (N = 3 model {back_model:.3f}, {100 * (back / back_model - 1):+.1f} %; "
          f"N = 1 would give {back_old:.3f})")
    assert up == pytest.approx(up_model, rel=0.10)
    assert back == pytest.approx(back_model, rel=0.10)
    # altitude held through the mass change (physical bound), heading turned to the new target
    step = [r for r in rows if r["phase"] == "step"]
    assert max(abs(r["z"] - r["target_z"]) for r in step) < 0.15
    last = rows[-1]
    assert last["att_yaw"] == pytest.approx(rec["yaw_target"], abs=1e-5)
    assert abs(wrap_angle(last["yaw"] - rec["yaw_target"])) < 0.15


def test_app_applies_a_set_without_resetting_the_loops(tmp_path):
    """In process, no link: a set reaches the controller and every position loop, integrals kept; IDA_ATT_Y
    turns only a flying task that has a heading."""
    app = app_for(["--connect", "udpout://127.0.0.1:9", "--task", "step", "--damping-thrust", "2"], tmp_path)
    app.personality = personality_from_heartbeat(12)  # PX4: rate-loop time constants 0.076 / 0.4 s
    app.cycle = app.make_cycle(app.personality)
    app.cycle.task = make_task(app.cfg.task, app.cfg.airframe, app.new_position_loop(), 0.0)
    loop = app.task.loop
    loop.integral = [0.1, -0.2, 0.3]
    assert loop.ff == pytest.approx(2.0)  # m k_T / m_d = 1 * 2 / 1
    assert app.params.table.set("IDA_MASS", 0.5).accepted and app.params.table.set("IDA_KT", 3.0).accepted
    assert app.controller.desired.mass == 0.5 and app.controller.desired.damping_thrust == 3.0
    assert loop.ff == pytest.approx(6.0) and loop.integral == [0.1, -0.2, 0.3]
    assert app.new_position_loop().ff == pytest.approx(6.0)  # a loop made later starts from the body in force
    assert not app.params.table.set("IDA_N_XX", 50.0).accepted and app.controller.desired.inertia[0][0] == 1.0
    res = app.params.table.set("IDA_ATT_Y", 1.0)
    assert not res.accepted and "no task is flying yet" in res.reason
    app.cycle.start_task()
    assert app.params.table.set("IDA_ATT_Y", 1.0).accepted and app.task.hover.yaw == 1.0
    assert app.params.table.value("IDA_ATT_Y") == 1.0
    assert app.params.table.set("IDA_N_XX", 0.05).accepted  # a pole at ~158 1/s: faster than the rate loop
    assert len(app.params.apply_warnings) == 1 and "roll" in app.params.apply_warnings[0]
    assert any("faster than the autopilot's rate loop" in m for m in app.stats.messages)
    app.phase = Phase.ACTIVE  # while commanding the vehicle the same body is refused, as are extreme m_d, k_T_bar
    res = app.params.table.set("IDA_N_YY", 0.05)
    assert not res.accepted and "in flight" in res.reason and "rate loop" in res.reason
    assert app.controller.desired.inertia[1][1] == 1.0
    res = app.params.table.set("IDA_MASS", 1e-6)
    assert not res.accepted and "0.2..5 x" in res.reason and app.controller.desired.mass == 0.5
    res = app.params.table.set("IDA_KT", 1e9)
    assert not res.accepted and "faster than the rotors" in res.reason and app.controller.desired.damping_thrust == 3
    app.phase = Phase.CONNECTING
    slide = app_for(["--connect", "udpout://127.0.0.1:9", "--task", "slide"], tmp_path)
    slide.cycle = slide.make_cycle(personality_from_heartbeat(12))
    slide.cycle.task = make_task(slide.cfg.task, slide.cfg.airframe, slide.new_position_loop(), 0.0)
    slide.cycle.start_task()
    res = slide.params.table.set("IDA_ATT_Y", 1.0)
    assert not res.accepted and "slide" in res.reason


async def test_ardupilot_routes_the_parameter_protocol_to_the_app(tmp_path):
    """ArduPilot personality, app in process: the list to (1, 0) (every component) gets the app's 14 parameters
    from 191 beside the autopilot's own; in flight, IDA_MASS is in force in the controller and the position loop,
    IDA_ATT_Y turns the hover's heading, a set violating eq. 36 is refused."""
    async with start_vehicle("--autopilot", "ardupilot", "--gcs", "udpin://127.0.0.1:0") as emu:
        client = await Client.open(f"udpout://127.0.0.1:{emu.ready['gcs_local_port']}", sysid=255, compid=190,
                                   keep=True)
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "3",
                       "--set-guid-options"], tmp_path)
        flight = asyncio.create_task(app.run())
        try:
            gs = GroundStation(client)
            client.send(client.mav.heartbeat_encode(6, 8, 0, 0, 4))
            await client.wait(lambda m: m.get_type() == "HEARTBEAT" and _from_app(m), 60)
            got: dict[str, Any] = {}

            def collect(m: Any) -> bool:
                if m.get_type() == "PARAM_VALUE" and _from_app(m):
                    got[m.param_id] = m
                return len(got) == len(PARAM_NAMES)

            done = client.expect(collect, 30)
            client.send(client.mav.param_request_list_encode(1, 0))
            await done
            # in flight (checked at each of the app's heartbeats, 1 Hz of vehicle time)
            await client.wait(lambda m: m.get_type() == "HEARTBEAT" and _from_app(m) and app.phase == "active"
                              and app.last_record is not None, 60)
            echo, _ = await gs.set("IDA_MASS", 0.8)
            heading = wrap_angle(app.task.yaw + 0.2)
            turned, _ = await gs.set("IDA_ATT_Y", heading)
            refused = await gs.refused("IDA_KR_Y", 0.5, 4.0, "eq. 36")  # K_R_bar - k_d N: 0.5 - 1 < 0
        finally:
            code = await flight
            client.close()
    assert code == 0, app.stats.exit_reason
    assert sorted(m.param_index for m in got.values()) == list(range(len(PARAM_NAMES)))
    assert echo.param_value == pytest.approx(0.8) and app.controller.desired.mass == pytest.approx(0.8)
    assert "IDA_KR_Y refused" in refused and app.controller.desired.damping_rot[2][2] == 4.0
    assert turned.param_value == pytest.approx(heading, abs=1e-6) and app.task.yaw == pytest.approx(heading)
    entry = next(s for s in app.stats.extra["param_sets"] if s["accepted"])
    assert entry["name"] == "IDA_MASS" and entry["first_step_t"] is not None
    assert app.task.loop.ff == pytest.approx(1.0 * 2.0 / 0.8)  # the position loop follows m_d


async def test_mavproxy_reads_and_sets_the_app_parameters(tmp_path):
    """MAVProxy (headless, commands on stdin) on the GCS link with ``--target-component 191``: ``param fetch``
    gets the 14 parameters, ``param set IDA_MASS 0.6`` is applied in flight, a refused value stays unchanged."""
    pytest.importorskip("MAVProxy", reason="MAVProxy not installed: pip install --no-deps mavproxy pynmeagps "
                                           "defusedxml")
    async with start_vehicle("--gcs", "udpin://127.0.0.1:0") as emu:
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "60"], tmp_path)
        flight = asyncio.create_task(app.run())
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{emu.ready['gcs_local_port']}",
            "--nowait", "--target-system", "1", "--target-component", "191", cwd=str(tmp_path),
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
        seen: list[bytes] = []

        async def cmd(text: str) -> None:
            proc.stdin.write(text.encode() + b"\n")  # type: ignore[union-attr]
            await proc.stdin.drain()  # type: ignore[union-attr]

        try:
            await cmd("set param_ftp 0")  # the app has no MAVLink FTP: the classic parameter protocol
            await cmd("param fetch")  # to 1:191, the app alone (the autopilot answers its own component)
            await read_until(proc, b"Received 14 parameters", seen)
            while app.phase != "active" or app.last_record is None:  # in flight: woken by each MAVProxy line
                await read_until(proc, b"", seen)
            await cmd("param set IDA_MASS 0.6")  # queued by MAVProxy, sent from its idle loop
            for _ in range(10):  # read it back until the set has gone through
                await cmd("param fetch IDA_MASS")
                if b"IDA_MASS = 0.6" in await read_until(proc, b"IDA_MASS = ", seen):
                    break
            assert b"IDA_MASS = 0.6000000\n" in seen
            await cmd("param set IDA_N_XX 100")  # eq. 36: K_R_bar (8) - k_d N (100) < 0
            await read_until(proc, b"eq. 36", seen)
        except BaseException:
            print("MAVProxy said:\n" + b"".join(seen).decode(errors="replace"))
            raise
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            app.request_stop("test done")
            code = await flight
    assert code == 0, app.stats.exit_reason
    assert app.controller.desired.mass == pytest.approx(0.6) and app.controller.desired.inertia[0][0] == 1.0
    names = [(s["name"], s["accepted"]) for s in app.stats.extra["param_sets"]]
    assert ("IDA_MASS", True) in names and ("IDA_N_XX", False) in names
