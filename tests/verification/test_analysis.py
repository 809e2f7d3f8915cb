"""verify() on a record of the verification task flown against a toy vehicle that *is* the desired body (attitude
by N η̈ + K̄_R η̇ + K_P (η − η*) = 0, thrust axis by m_d u̇ = −k̄_T u + (m_d/m)(z_ρ − m g)): the body is found,
a body made 30 % lighter in inertia is caught (exit 3), and each kind of unusable record is refused (exit 2)
with its reason. Also the CSV reader, on a CSV written in the flight's schema."""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import numpy as np
import pytest

from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.physics.params import DesiredPhysics
from offboard.records.record import CSV_COLUMNS
from offboard.tasks.base import TaskInput
from offboard.tasks.hover import HoverTask
from offboard.tasks.position_loop import PositionGains, PositionLoop
from offboard.tasks.verify import VerifyParams, VerifyTask
from offboard.verification.analysis import EXIT_FAIL, EXIT_OK, EXIT_REFUSED, VerifyRules, verify
from offboard.verification.fit import ThrustPlant
from offboard.verification.record import FlightRecord, load_csv
from offboard.verification.report import table

N, KP, KR = 1.0, (16.0, 16.0, 4.0), (8.0, 8.0, 4.0)
MD, KT, M, G = 1.0, 2.0, 1.0, 9.81
DESIRED = DesiredPhysics(mass=MD, inertia=(N, N, N), stiffness=KP, damping_thrust=KT, damping_rot=KR)
PLANT = ThrustPlant(0.0, 0.0, G)


def toy_record(accel_gain: float = 1.0, dead_cycles: int = 0, lag: float = 0.0, n: float = N,
               lead: MotorLeadParams | None = None) -> FlightRecord:
    """Fly VerifyTask(repeats=1, thrust_pairs=2) against the toy vehicle at 250 Hz (8 sub-steps per cycle) as the
    app flies a vehicle: the law evaluated once per cycle on the state of that cycle and held until the next;
    ``accel_gain`` scales the rotational acceleration (a vehicle whose torque is that much too strong). The
    record has the law's rates and torque (N × the asked acceleration), so the loop's timing is measured. With
    ``dead_cycles`` the law's rotational output acts that many cycles late, and with ``lag`` [s] through a
    first-order lag (an actuation path as the rate loop or the rotors make it). ``n``: the desired inertia (and the
    toy's J, so the torque is n × the acceleration). With ``lead`` the torque goes through the app's own motor
    lead (MotorLagCompensator) and then the rotors' lag T_m before it acts."""
    loop = PositionLoop(M, G, M * KT / MD, 20.0, PositionGains())
    task = VerifyTask(HoverTask(loop, 0.0, 2.0, target=(0.0, 0.0, -2.0), yaw=0.0),
                      VerifyParams(repeats=1, thrust_pairs=2))
    dt, sub = 0.004, 8
    h = dt / sub
    eta, deta = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    pos, vel = [0.0, 0.0, -2.0], [0.0, 0.0, 0.0]
    rows, phases, law_io = [], [], []
    pending: list[list[float]] = [[0.0, 0.0, 0.0]] * dead_cycles
    w = [0.0, 0.0, 0.0]
    rotor = [0.0, 0.0, 0.0]  # the rotors' torque / J, through T_m
    comp = MotorLagCompensator(lead) if lead is not None else None
    t = 0.0
    while t < 400.0:
        out = task.update(TaskInput(t, tuple(pos), tuple(vel), tuple(eta), rates=tuple(deta), landed=False))
        att, zr = out.attitude, out.z[0]
        acc = [(-KR[i] * deta[i] - KP[i] * (eta[i] - att[i])) / n for i in range(3)]  # the law, on this cycle's state
        du = (KT * vel[2] + MD / M * (zr - M * G)) / MD  # m_d u' = -k_T u + (m_d/m)(z - m g), u = -vz
        rows.append((t, *eta, *vel, *out.attitude, out.z[0]))
        law_io.append((*deta, *(n * a for a in acc)))
        phases.append(out.phase)
        if out.done:
            break
        if comp is not None:  # the lead on the torque n × acc, committed as given (no saturation in the toy)
            c = comp.step(t, tuple(n * a for a in acc)).torque
            comp.commit(c)
            acc = [c[i] / n for i in range(3)]
        pending.append(acc)
        act = pending.pop(0)
        tm = lead.time_constant if lead is not None else 0.0
        for _ in range(sub):  # semi-implicit Euler, plain floats (fast); the law's output held over the cycle
            for i in range(3):
                rotor[i] = rotor[i] + (act[i] - rotor[i]) * (1.0 - math.exp(-h / tm)) if tm > 0.0 else act[i]
                w[i] = w[i] + (rotor[i] - w[i]) * h / lag if lag > 0.0 else rotor[i]
                deta[i] += accel_gain * w[i] * h
                eta[i] += deta[i] * h
            vel[0] += -G * math.sin(eta[1]) * h
            vel[1] += G * math.sin(eta[0]) * h
            vel[2] -= du * h
            for i in range(3):
                pos[i] += vel[i] * h
        t += dt
    a = np.array(rows)
    lp = np.array(law_io)
    return FlightRecord(a[:, 0], tuple(phases), a[:, 1:4], a[:, 4:7], a[:, 7:10], a[:, 10], np.zeros(len(a), bool),
                        ("",) * len(a), "toy", lp[:, :3], lp[:, 3:], np.ones(len(a), bool))


@pytest.fixture(scope="module")
def record() -> FlightRecord:
    return toy_record()


def test_the_desired_body_is_found(record):
    v = verify(record, DESIRED, M, PLANT)
    assert v.exit_code == EXIT_OK, (v.problems, [(q.name, q.ratio) for q in v.quantities])
    got = {q.name: q for q in v.quantities}
    assert set(got) == {f"{k}_{a}" for k in ("N", "K_R") for a in ("roll", "pitch", "yaw")} | {"m_d", "m_thrust"}
    for q in got.values():
        assert q.ratio == pytest.approx(1.0, abs=0.01), q.name
        assert q.low <= q.achieved <= q.high
    assert v.as_dict()["verdict"] == "within tolerance"


def test_a_30_percent_stronger_torque_shows_as_a_lighter_inertia():
    """ω̇ 1.3 × what the law asked (the actuator path with a vehicle file whose J is 30 % too large): N̂ = N/1.3,
    K̂_R = K̄_R (both of the law's gains act through the same too-strong torque), exit 3."""
    v = verify(toy_record(1.3), DESIRED, M, PLANT, inertia=np.eye(3) * N)
    assert v.exit_code == EXIT_FAIL
    for a in ("roll", "pitch", "yaw"):  # the timing fit's gain times the law's J: 1.3 × the asked acceleration
        assert v.loop[a]["actuation_gain"] == pytest.approx(1.3, rel=0.02), a
        assert v.loop[a]["law_ratio"][f"N_{a}"] == pytest.approx(1.0, abs=0.02), a  # the law's body is right
    assert "realised/asked acceleration 1.3" in table(v)
    got = {q.name: q.ratio for q in v.quantities}
    for a in ("roll", "pitch", "yaw"):
        assert got[f"N_{a}"] == pytest.approx(1 / 1.3, abs=0.01)
        assert got[f"K_R_{a}"] == pytest.approx(1.0, abs=0.01)


def test_the_loops_delay_is_measured_and_not_taken_for_the_body():
    """The law's output acting 2 cycles (8 ms) late through a 15 ms lag: the continuous fit sees a body 2 % lighter
    in roll; the loop's fit measures the dead time and lag and finds the body within 1 %."""
    # 15 %: as flown, yaw's slow body (K_P/N = 4 1/s²) with 23 ms of delay left in it is 10 % light, which the
    # verdict at the default 10 % counts (test_a_loop_slow_enough_to_make_another_body_fails...)
    v = verify(toy_record(1.0, 2, 0.015), DESIRED, M, PLANT, VerifyRules(tolerance=0.15))
    got = {q.name: q.ratio for q in v.quantities}
    for a in ("roll", "pitch", "yaw"):
        lp = v.loop[a]
        assert lp["dead_time_s"] == pytest.approx(0.008, abs=0.003), a
        assert lp["lag_s"] == pytest.approx(0.015, abs=0.005), a
        assert got[f"N_{a}"] == pytest.approx(1.0, abs=0.01), a
        assert got[f"K_R_{a}"] == pytest.approx(1.0, abs=0.01), a
    assert v.loop["roll"]["as_flown"]["N_roll"] < 0.985  # the delay, left in the body, shows as a lighter inertia
    assert v.exit_code == EXIT_OK


def test_the_motor_lead_is_a_known_block_of_the_loop():
    """A light body (N = 0.3) on lead-compensated 20 ms rotors (the torque path's, ``--motor-lead 100``): with the
    lead in the loop's model the timing fit finds no dead time or lag beyond it and every N̂ and K̂_R is within
    1 %; the same record with the lead left out is read as extra delay, yaw's N̂ more than 1.5 % heavy."""
    lead = MotorLeadParams(0.02, 100.0, max_deficit=1e3)
    rec = toy_record(n=0.3, lead=lead)
    light = replace(DESIRED, inertia=(0.3, 0.3, 0.3))
    v = verify(rec, light, M, PLANT, lead=lead)
    got = {q.name: q.ratio for q in v.quantities}
    for a in ("roll", "pitch", "yaw"):
        assert v.loop[a]["lead"] == {"time_constant_s": 0.02, "bandwidth_rad_s": pytest.approx(75.0)}, a
        assert v.loop[a]["dead_time_s"] + v.loop[a]["lag_s"] <= 0.002, a
        assert got[f"N_{a}"] == pytest.approx(1.0, abs=0.01), a
        assert got[f"K_R_{a}"] == pytest.approx(1.0, abs=0.01), a
    assert "after the motor lead (75 rad/s on rotors of 20 ms, modelled)" in table(v)
    without = {q.name: q.ratio for q in verify(rec, light, M, PLANT).quantities}
    assert without["N_yaw"] > 1.015, without


def test_a_loop_slow_enough_to_make_another_body_fails_though_the_laws_body_is_right():
    """16 ms dead time and a 20 ms lag: the fit in the law's loop finds the desired body on every axis, but as
    flown yaw (its slow K_P/N = 4 1/s² body) behaves 16 % lighter: the vehicle is not what was asked, exit 3, with
    the axis and the reason named."""
    v = verify(toy_record(1.0, 4, 0.02), DESIRED, M, PLANT)
    assert all(q.ratio == pytest.approx(1.0, abs=0.01) for q in v.quantities)
    assert v.loop["yaw"]["as_flown"]["N_yaw"] < 0.9
    assert v.exit_code == EXIT_FAIL
    assert any(n.startswith("N_yaw: as flown") for n in v.notes), v.notes


def test_a_hover_without_steps_is_refused_naming_what_is_missing(record):
    hover = [i for i, p in enumerate(record.phase) if not p.startswith("verify_")]
    r = _rows(record, hover)
    v = verify(r, DESIRED, M, PLANT)
    assert v.exit_code == EXIT_REFUSED
    assert "no step windows" in v.problems[0] and "verify_<roll|pitch|yaw|thrust>_<k>" in v.problems[0]


def test_a_flight_that_stopped_early_is_refused(record):
    n = record.phase.index("verify_recenter_pitch")
    v = verify(_rows(record, list(range(n))), DESIRED, M, PLANT)
    assert v.exit_code == EXIT_REFUSED
    assert any("before verify_done" in p for p in v.problems)


def test_too_few_steps_saturation_and_unsettled_windows_are_named(record):
    keep = [i for i, p in enumerate(record.phase) if p not in ("verify_roll_3", "verify_roll_4")]
    v = verify(_rows(record, keep), DESIRED, M, PLANT)
    assert v.exit_code == EXIT_REFUSED and any(p.startswith("too few steps on roll: 1 up and 1 down") for p in
                                               v.problems), v.problems
    sat = record.saturated.copy()
    sat[[i for i, p in enumerate(record.phase) if p == "verify_pitch_2"]] = True
    v = verify(replace(record, saturated=sat), DESIRED, M, PLANT)
    assert v.exit_code == EXIT_REFUSED and any(p.startswith("saturation in verify_pitch_2") for p in v.problems)
    # cut the yaw window 1 before it settles: the last rows of the window still moving
    idx = [i for i, p in enumerate(record.phase) if p == "verify_yaw_1"]
    keep = [i for i in range(len(record.t)) if i not in idx[len(idx) // 4:]]
    v = verify(_rows(record, keep), DESIRED, M, PLANT)
    assert v.exit_code == EXIT_REFUSED and any(p.startswith("verify_yaw_1 never settled") for p in v.problems)


def test_csv_round_trip(record, tmp_path):
    """A CSV in the flight's schema (CSV_COLUMNS, yaw wrapped as logged) reads back as the record, yaw unwrapped."""
    path = tmp_path / "flight.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        col = {c: i for i, c in enumerate(CSV_COLUMNS)}
        for i in range(record.t.size):
            row: list[object] = [""] * len(CSV_COLUMNS)
            vals = {"t": record.t[i], "phase": record.phase[i], "z_rho": record.z_rho[i], "saturated": 0}
            for j, c in enumerate(("roll", "pitch", "yaw")):
                vals[c] = record.euler[i, j] if c != "yaw" else math.remainder(record.euler[i, j], 2 * math.pi)
                vals["att_" + c] = record.attitude_sp[i, j]
            for j, c in enumerate(("vx", "vy", "vz")):
                vals[c] = record.velocity[i, j]
            for k, x in vals.items():
                row[col[k]] = x
            w.writerow(row)
    back = load_csv(path)
    assert back.phase == record.phase
    assert np.allclose(back.euler, record.euler) and np.allclose(back.attitude_sp, record.attitude_sp)
    assert np.allclose(back.velocity, record.velocity) and np.allclose(back.z_rho, record.z_rho)


def _rows(r: FlightRecord, idx: list[int]) -> FlightRecord:
    ix = np.array(idx, dtype=int)
    return replace(r, t=r.t[ix], phase=tuple(r.phase[i] for i in idx), euler=r.euler[ix], velocity=r.velocity[ix],
                   attitude_sp=r.attitude_sp[ix], z_rho=r.z_rho[ix], saturated=r.saturated[ix],
                   param_set=tuple(r.param_set[i] for i in idx), rates=None if r.rates is None else r.rates[ix],
                   torque=None if r.torque is None else r.torque[ix],
                   velocity_new=None if r.velocity_new is None else r.velocity_new[ix])
