"""Paper Fig. 4 through the app: a 1 N m, 1 s roll impulse on the tool with ``--wrench sensor``, and what the
desired inertia predicts for the *real* actuator (docs/impulse.md has the whole argument and every figure).

The issue asks that the response be the one the desired inertia predicts, N φ̈ + K̄_R φ̇ + K_P φ = τ_e, so that a
bigger N gives a smaller peak roll (ideal peaks 0.0622 / 0.0569 / 0.0436 rad for N = 0.3 / 1 / 3 kg m²). With the
1 kg quad X (J = 0.025 kg m², motor lag T_m = 20 ms) the flight does not give that, for a physical reason:

* The cancellation of a *step* torque is late by T_m plus the sensor's sample-and-hold (100 Hz), the loop (250 Hz),
  the link and the autopilot tick. Meanwhile the 1 N m acts uncancelled on the real body: the app's log shows
  the body spinning up at τ / J = 40 rad/s² for the first 8–12 ms and reaching ~1 rad/s.
* The IDA-PBC law has no memory: it takes that rate as the desired body's own velocity, a momentum N ΔL / J,
  i.e. 12 / 40 / 120 times the missing impulse ΔL for N = 0.3 / 1 / 3 (N ≫ J: the precompensated system (10)
  has unit inertia). The bigger N, the further it carries the body: bigger N → *bigger* peak (measured 0.075 /
  0.147 / 0.206 rad at speedup 2).
* The acceptance's 25 % for N = 3 allows ≲ 2 mN m s uncancelled, i.e. ≲ 2 ms of *total* delay at 1 N m. Faster
  motors alone do not get there (2 ms motors, 100 Hz sensor: +27 % at N = 3 with no link delay at all); the
  impulse-conserving lead of offboard/motor_lead.py with a 1 kHz sensor and loop does, with ≤ 2 ms of link
  delay (prediction within 1 %): the app's ``--sensor-rate`` and ``--motor-lead``, off by default; the emulator's
  I/O batching adds 2–9 ms unless ``--tick 0.001`` at speedup 1.

What the desired inertia predicts *for the real actuator* is the lag-inclusive prediction
:func:`lag_inclusive_peak`: what the app would command is the app's own control cycle (:func:`app_cycle`:
ControlCycle with the actuator output and the sensor wrench), the plant is the emulator's (the emulated PX4 mixer,
sim.rotors, sim.rigid_body), with the sensor sampled at the instants of the flight's own .tlog, the loop at its
ATTITUDE stamps, the autopilot tick, and one unknown, the link delay
(the emulator batches its I/O every 4 ms of wall time, i.e. 8 ms of simulated time at speedup 2, more when the
machine is loaded), fitted on the first 100 ms after each edge of the pulse. The peaks, 0.15–0.5 s after the
edges, are then *predicted*; each flight must be within 10 % of it, the reversed order must show in flight and
prediction, and the ideal model must stay below 0.75 × the flight for N = 1 and 3: this test fails, and must give
way to the issue's acceptance as written, the day the flight agrees with the paper. A run whose fitted delay
exceeds 25 ms was starved by the machine (the emulator's batch is 8 ms) and fails saying so. With 2 ms motors
(config/vehicles/quad_x_fast_motors.toml, given to emulator and app) the flight falls inside the prediction's band;
three checks of the prediction itself (it is the ideal model when nothing lags; 20 ms motors alone reverse the
order; the motor lead at 1 kHz with 2 ms of link meets the ideal model) complete it.
"""

from __future__ import annotations

import bisect
import csv
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from offboard.config.airframe import Airframe, load_airframe
from offboard.config.fly import FlyOptions
from offboard.flight.cycle import ControlCycle
from offboard.output.actuator import ActuatorMixer
from offboard.output.adapters import ActuatorOutput
from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.output.thrust import ThrustModel
from offboard.physics import DesiredPhysics, IdaPbcController
from offboard.physics.rotations import euler_from_quat
from offboard.records.record import CycleRecord
from offboard.tasks.fixed import FixedInputTask
from offboard.tasks.slide import SlideParams
from offboard.telemetry.state import HEARTBEAT, POSITION, WRENCH, Attitude, LocalPosition, TelemetryState, ToolWrench
from offboard.telemetry.wrench import SensorWrench
from sim.autopilot.control import Mixer
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams
from sim.rotors import QuadRotors
from tests.e2e.harness import IDEAL, ROOT, Truth, fly_subprocess, start_vehicle, zenoh_endpoint

KP, KP_YAW = 16.0, 4.0
WORLD = "tests/e2e/worlds/roll_impulse_tool.toml"
_PULSE = tomllib.loads((ROOT / WORLD).read_text())["tool_wrench"][0]
PULSE_START, PULSE_LENGTH = float(_PULSE["start"]), float(_PULSE["duration"])  # s of simulated time, s
PULSE_TORQUE = float(_PULSE["torque_body"][0])  # N m about the body x axis (roll)
# s of simulated time of the peak roll: the peaks come 0.15-0.5 s after the pulse's edges (ideal model: 0-0.11 s
# after its end), so the window ends 1 s after the end edge (it was 2 s: a twelfth of every flight that no figure
# changed); each flight's peak must come PEAK_BEFORE_END before the window's end (_flight): a window too short
# fails there instead of reporting its edge as the peak
WINDOW = (PULSE_START, PULSE_START + PULSE_LENGTH + 1.0)
PEAK_BEFORE_END = 0.3  # s
STOP_AFTER_WINDOW = 0.05  # s of simulated time the flight goes on past WINDOW before the app is stopped
# s of wall time a flight may take before it counts as hung: in lockstep the figures do not depend on it, and a
# 1 kHz torque-path flight took over 300 s beside four other engineers' runs on the 2-core machine (load 20-29)
FLIGHT_WALL_TIMEOUT = 900.0
SPEEDUP = 2  # the app keeps up on a loaded 2-core machine (at 3 it fell behind there: stale telemetry)
EMULATOR_TICK = 0.004  # s of wall time between two looks of the emulator at its links (sim/emulator/config.py tick_s)
AP_PERIOD = 0.002  # s, the emulated autopilot's loop (--rate-loop-hz 500)
PHYSICS_DT = 0.001  # s
VEHICLE = load_airframe(ROOT / "config/vehicles/quad_x.toml")
FAST = load_airframe(ROOT / "config/vehicles/quad_x_fast_motors.toml")  # 2 ms motors, all else the same


def model_peak_roll(n: float, kr: float, kp: float, torque: float = 1.0, length: float = 1.0) -> float:
    """Largest |φ| [rad] of the ideal model N φ̈ + K̄_R φ̇ + K_P φ = τ for a torque pulse (semi-implicit Euler)."""
    dt, x, v, t, peak = 1e-4, 0.0, 0.0, 0.0, 0.0
    while t < length + 10.0:
        u = torque if t < length else 0.0
        v += (u - kr * v - kp * x) / n * dt
        x += v * dt
        t += dt
        peak = max(peak, abs(x))
    return peak


def desired_body(n: float) -> DesiredPhysics:
    """The flight's desired body: N = n I, K_P = diag(16, 16, 4), critically damped K̄_R = 2 √(K_P N)."""
    kr = 2.0 * math.sqrt(KP * n)
    return DesiredPhysics(mass=1.0, inertia=(n, n, n), stiffness=(KP, KP, KP_YAW), damping_thrust=2.0,
                          damping_rot=(kr, kr, 2.0 * math.sqrt(KP_YAW * n)), attitude=(0.0, 0.0, 0.0))


def app_cycle(n: float, vehicle: Airframe = VEHICLE, lead_bandwidth: float | None = None) -> ControlCycle:
    """What the app would command in the pulse flight: its own control cycle (offboard/flight/cycle.py), as
    ``--output actuator --wrench sensor`` builds it (the app's ActuatorMixer and thrust limit, the motor lead of
    ``--motor-lead`` when given), flying z = (m g, 0, 0, 0) and η* = 0 for the desired body of :func:`desired_body`.

    The cycle's tilt pre-check is set out of reach (a link delay the fit tries may tilt the body further than the
    app's limit; the flights never do: they end with exit code 0).
    """
    mixer = ActuatorMixer(vehicle)
    lead = None if lead_bandwidth is None else \
        MotorLagCompensator(MotorLeadParams(vehicle.motor_time_constant, lead_bandwidth))
    output = ActuatorOutput(mixer, FlyOptions.max_thrust_fraction * ThrustModel.from_airframe(vehicle).total_max, lead)
    cycle = ControlCycle(IdaPbcController(vehicle.vehicle_params(), desired_body(n)), output, SensorWrench(),
                         max_tilt=math.pi, tool_offset=SlideParams().tool_offset, position_name="simulated position")
    cycle.task = FixedInputTask((vehicle.mass * vehicle.gravity, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    cycle.start_task()
    return cycle


def lag_inclusive_peak(n: float, sensor_times: Sequence[float], loop_times: Sequence[float],
                       link_delay: float | tuple[float, float],
                       vehicle: Airframe = VEHICLE, t0: float = PULSE_START - 0.1, t1: float = WINDOW[1],
                       trace: list[tuple[float, float, float]] | None = None,
                       lead_bandwidth: float | None = None) -> float:
    """Peak |roll| [rad] in ``WINDOW`` of the pulse flown by the real parts with the real delays.

    Parameters
    ----------
    n : float
        Desired inertia N = n I [kg m²].
    sensor_times, loop_times : sequences of float
        Simulated times [s] at which the force/torque sensor sampled and the app's loop ran (ATTITUDE stamps).
    link_delay : float or (float, float)
        Time [s] from a loop's ATTITUDE stamp to the setpoint being available to the autopilot; it is applied at
        the autopilot's next tick (every ``AP_PERIOD``). Two values: one for the loops before the middle of the
        pulse (its start), one after (its end): a run's link delay varies with the machine's load.
    vehicle : Airframe
        Mass, inertia, rotors (with their motor lag) of plant and controller.
    t0, t1 : float
        Simulated span [s], from hover at rest (``t0`` before the pulse).
    trace : list, optional
        Receives (t [s], roll [rad], roll rate [rad/s]) after every physics step.
    lead_bandwidth : float, optional
        The app's ``--motor-lead`` (offboard.output.motor_lead's compensator, this bandwidth [rad/s], the vehicle's
        motor lag) between the law and the mixer.

    Notes
    -----
    What the app would command is :func:`app_cycle`'s ``ControlCycle.step``, fed TelemetryState samples: at each
    loop stamp the ATTITUDE and position of the state then (stamped with the loop's time) and the newest sensor
    sample not later than it (the pulse's torque on the tool if that sample lies inside the pulse, zeros
    otherwise; its own stamp, so it goes stale as in the app). The plant is the emulator's: the autopilot mixes
    the cycle's controls with the emulated PX4 mixer; the rotors' first-order lag and the rigid body (RK4, drag)
    are its own classes.
    """
    cycle = app_cycle(n, vehicle, lead_bandwidth)
    state = TelemetryState({POSITION: 0.01, HEARTBEAT: 1.0, WRENCH: 0.01})  # the app's 100 Hz sensor: 50 ms limit
    ap_mixer = Mixer(vehicle)
    rotors = QuadRotors.from_airframe(vehicle)
    hover = rotors.hover_commands(vehicle.mass, vehicle.gravity)
    rotors = QuadRotors(rotors.params, hover)
    body = RigidBody(RigidBodyParams.from_airframe(vehicle), BodyState.from_euler((0.0, 0.0, -2.0)), time=t0)
    zero = (0.0, 0.0, 0.0)
    pulse = (PULSE_TORQUE, 0.0, 0.0)

    def wrench(t, p, v, q, w):
        return zero, (pulse if PULSE_START <= t < PULSE_START + PULSE_LENGTH else zero)

    delays = (link_delay, link_delay) if isinstance(link_delay, (int, float)) else tuple(link_delay)
    s_times = sorted(t for t in sensor_times if t <= t1)  # the samples before t0 too: the newest is held
    l_times = sorted(t for t in loop_times if t0 <= t <= t1)
    pending: list[tuple[float, tuple[float, ...]]] = []
    commands: Sequence[float] = hover
    controls = None
    peak = 0.0
    li = 0
    n_ctrl = round(AP_PERIOD / PHYSICS_DT)
    k0 = round(t0 / PHYSICS_DT)
    for k in range(k0, round(t1 / PHYSICS_DT)):
        t = k * PHYSICS_DT
        while li < len(l_times) and l_times[li] <= t + 1e-9:
            now = l_times[li]
            s = body.flat
            i = bisect.bisect_right(s_times, now + 1e-9) - 1
            if i >= 0 and (state.wrench is None or state.wrench.t != s_times[i]):
                ts = s_times[i]
                state.wrench = ToolWrench(ts, zero, pulse if PULSE_START <= ts < PULSE_START + PULSE_LENGTH else zero)
                state.stamp(WRENCH, ts)
            state.position = LocalPosition(now, (s[0], s[1], s[2]), (s[3], s[4], s[5]))
            state.stamp(POSITION, now)
            state.stamp(HEARTBEAT, now)
            rec = cycle.step(Attitude(now, euler_from_quat((s[6], s[7], s[8], s[9])), (s[10], s[11], s[12])), state)
            assert isinstance(rec, CycleRecord), f"the app's cycle answered {rec!r} at t = {now:.4f} s"
            late = delays[0] if now < PULSE_START + 0.5 * PULSE_LENGTH else delays[1]
            pending.append((now + late, rec.setpoint))
            li += 1
        if k % n_ctrl == 0:
            while pending and pending[0][0] <= t + 1e-9:
                controls = pending.pop(0)[1]
            if controls is not None:
                commands = ap_mixer.mix(*controls)[0]
        rotors.step(PHYSICS_DT, commands)
        rho, tau = rotors.wrench()
        body.step(PHYSICS_DT, rho, tau, wrench)
        s = body.flat
        roll = euler_from_quat((s[6], s[7], s[8], s[9]))[0]
        if t + PHYSICS_DT >= WINDOW[0]:
            peak = max(peak, abs(roll))
        if trace is not None:
            trace.append((t + PHYSICS_DT, roll, s[10]))
    return peak


def flight_sample_times(tlog: Path) -> tuple[list[float], list[float]]:
    """(FT_SENSOR sample stamps, ATTITUDE stamps) [s of simulated time] that the app received, from its .tlog."""
    log = mavutil.mavlink_connection(str(tlog))
    sensor, loop = [], []
    while (m := log.recv_match(type=["DEBUG_FLOAT_ARRAY", "ATTITUDE"])) is not None:
        if m.get_type() == "ATTITUDE":
            loop.append(m.time_boot_ms * 1e-3)
        elif (m.name if isinstance(m.name, str) else m.name.decode()).rstrip("\x00") == "FT_SENSOR":
            sensor.append(m.time_usec * 1e-6)
    log.close()
    return sensor, loop


def flight_edges(csv_path: Path, span: float = 0.1) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """(t [s], roll rate p [rad/s]) the app's loop saw in the first ``span`` s after the pulse's start and end."""
    with csv_path.open() as f:
        rows = [(float(r["t"]), float(r["p"])) for r in csv.DictReader(f)]
    end = PULSE_START + PULSE_LENGTH
    return ([(t, p) for t, p in rows if PULSE_START < t <= PULSE_START + span],
            [(t, p) for t, p in rows if end < t <= end + span])


def _rate_rms(n: float, sensor_times: Sequence[float], loop_times: Sequence[float], delays: tuple[float, float],
              seen: Sequence[tuple[float, float]], vehicle: Airframe) -> float:
    """RMS [rad/s] between the roll rate the loop saw and the prediction's at the same stamps."""
    tr: list[tuple[float, float, float]] = []
    lag_inclusive_peak(n, sensor_times, loop_times, delays, vehicle, t0=PULSE_START - 0.01,
                       t1=max(t for t, _ in seen) + 0.002, trace=tr)
    rate = {round(t, 6): w for t, _, w in tr}
    err = [rate[round(t, 6)] - p for t, p in seen if round(t, 6) in rate]
    return math.sqrt(sum(e * e for e in err) / max(1, len(err)))


START_DELAY_MAX, END_DELAY_MAX = 0.030, 0.060  # s: the ends of the two delay grids of fit_link_delay


def fit_link_delay(n: float, sensor_times: Sequence[float], loop_times: Sequence[float],
                   onset: Sequence[tuple[float, float]], offset: Sequence[tuple[float, float]],
                   vehicle: Airframe = VEHICLE) -> tuple[tuple[float, float], tuple[float, float]]:
    """Link delays [s] at the pulse's start and end that best match the roll rate the loop saw there.

    ``onset`` and ``offset`` are (t [s], p [rad/s]) of the first 100 ms after the pulse's start and end. Only those
    are fitted (the start delay first, 0–30 ms by 1 ms; then the end delay, 0–60 ms by 2 ms, the autopilot's
    tick); the peaks, 0.15–0.5 s after each edge, are then predicted, not fitted. Until the rotors answer, the body
    spins up at τ / J = 40 rad/s², so each edge shows how late they did; the link delay of a run is not constant
    (the emulator's I/O batches, the machine's load), so each edge gets its own. Returns the delays and the RMS
    [rad/s] of each fit.
    """
    d1, r1 = min(((d, _rate_rms(n, sensor_times, loop_times, (d, d), onset, vehicle))
                  for d in (k * 1e-3 for k in range(round(START_DELAY_MAX / 1e-3) + 1))), key=lambda x: x[1])
    d2, r2 = min(((d, _rate_rms(n, sensor_times, loop_times, (d1, d), offset, vehicle))
                  for d in (k * 2e-3 for k in range(round(END_DELAY_MAX / 2e-3) + 1))), key=lambda x: x[1])
    return (d1, d2), (r1, r2)


async def _flight(tmp_path: Path, n: float, vehicle: str = "config/vehicles/quad_x.toml", speedup: float = SPEEDUP,
                  emulator_args: Sequence[str] = (), app_args: Sequence[str] = (), output: str = "actuator"):
    """Fly the pulse on ``output`` (``actuator``: PX4 1.13's SET_ACTUATOR_CONTROL_TARGET; ``torque``: PX4 main's
    Zenoh bridge); (peak |roll| [rad] of the truth in WINDOW, the flight's .tlog, its CSV)."""
    desired = desired_body(n)
    kr, kry = desired.damping_rot[0][0], desired.damping_rot[2][2]
    d = tmp_path / f"n{n}"
    d.mkdir()
    ep = zenoh_endpoint()
    px4 = ("--px4-version", "1.13") if output == "actuator" else ("--px4-version", "main", "--zenoh", ep)
    async with start_vehicle(*IDEAL, "--truth-rate", "200", *px4,  # paper-like: the ideal world
                              "--vehicle", vehicle, "--world", WORLD, *emulator_args) as emu:
        truth = await Truth.open(emu.truth_url)
        # Every figure of these tests is taken up to the window's end (the truth's peak, the .tlog's sample
        # instants, the CSV's edges): the app is stopped there (SIGTERM, as Ctrl-C: exit 0) instead of flying the
        # task's hover after the hold (hold_attitude.toml holds to 11.05 s, then 3 s of hover), a fifth of each
        # flight. In lockstep what came before is the same bit for bit; on a loaded machine the signal may land
        # late, even after the task's own end.
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--vehicle", vehicle, "--task-file", "tests/e2e/worlds/hold_attitude.toml",
             "--arm", "--output", output, "--wrench", "sensor", "--desired-inertia", f"{n},{n},{n}",
             "--stiffness", f"{KP},{KP},{KP_YAW}", "--damping-rot", f"{kr},{kr},{kry}",
             *(("--zenoh", ep) if output == "torque" else ()), *app_args], d, timeout=FLIGHT_WALL_TIMEOUT,
            stop=truth.until_time(WINDOW[1] + STOP_AFTER_WINDOW, timeout=FLIGHT_WALL_TIMEOUT))
        truth.close()
    assert code == 0, summary.get("exit_reason", err[-2000:])
    assert summary.get("exit_reason") in ("interrupted (SIGTERM)", "task step: complete"), err[-2000:]
    step_start = min((t for t, phase in summary.get("phases", []) if phase == "step"), default=math.inf)
    assert step_start < PULSE_START - 1.0, f"the hold began at {step_start} s, too late for the pulse at {PULSE_START}"
    t = np.array([s.t for s in truth.samples])
    roll = np.array([truth.euler(s)[0] for s in truth.samples])
    window = (t >= WINDOW[0]) & (t <= WINDOW[1])
    assert window.sum() > 0.9 * 200 * (WINDOW[1] - WINDOW[0])  # the truth covered the window
    t_peak = float(t[window][np.argmax(np.abs(roll[window]))])
    assert t_peak < WINDOW[1] - PEAK_BEFORE_END, (
        f"N = {n}: the largest |roll| of the window {WINDOW} s is at {t_peak:.3f} s, at its end: the window is "
        "too short")
    (tlog,) = d.glob("*.tlog")
    (log,) = d.glob("flight-*.csv")
    with log.open() as f:
        last = max(float(r["t"]) for r in csv.DictReader(f))
    assert last >= WINDOW[1], f"the app's loop ended at {last} s, before the window's end {WINDOW[1]} s"
    return float(np.max(np.abs(roll[window]))), tlog, log


TOLERANCE = 0.10  # relative, flight peak against the lag-inclusive prediction at the fitted link delay
ONSET_RMS_MAX = 0.06  # of the edge's largest |p|: the fitted edge must really match


@pytest.mark.e2e
async def test_roll_impulse_follows_the_lag_inclusive_prediction(tmp_path):
    peaks, pred, ideal = {}, {}, {}
    # one after the other: flown at once, the three preparations (free-running until the app streams) pushed a
    # take-off past the pulse's hold in one CI run
    for n in (0.3, 1.0, 3.0):
        peaks[n], tlog, log = await _flight(tmp_path, n)
        sensor, loop = flight_sample_times(tlog)
        onset, offset = flight_edges(log)
        delays, rms = fit_link_delay(n, sensor, loop, onset, offset)
        pred[n] = lag_inclusive_peak(n, sensor, loop, delays)
        ideal[n] = model_peak_roll(n, desired_body(n).damping_rot[0][0], KP)
        print(f"N = {n}: flight {peaks[n]:.4f} rad, lag-inclusive {pred[n]:.4f} (link delays {delays[0] * 1e3:.0f} / "
              f"{delays[1] * 1e3:.0f} ms, RMS {rms[0]:.3f} / {rms[1]:.3f} rad/s), ideal {ideal[n]:.4f}")
        # The run's own delay is part of the prediction (a loaded machine lengthens it: 28 ms once in CI, against
        # the usual 0-10 ms). The fit is valid only if it found its minimum inside the grid, not at the grid's end.
        assert delays[0] < START_DELAY_MAX and delays[1] < END_DELAY_MAX, (
            f"N = {n}: fitted link delays {delays[0] * 1e3:.0f} / {delays[1] * 1e3:.0f} ms at the end of the searched "
            f"range (the emulator's I/O batch is {EMULATOR_TICK * SPEEDUP * 1e3:.0f} ms): the machine is overloaded")
        for edge, r in zip((onset, offset), rms, strict=True):
            assert r < ONSET_RMS_MAX * max(abs(p) for _, p in edge), (n, rms)
    for n in peaks:
        assert peaks[n] == pytest.approx(pred[n], rel=TOLERANCE), n
    # what the lag does: the order is the reverse of the ideal model's, in the flight and in the prediction
    assert peaks[0.3] < peaks[1.0] < peaks[3.0]
    assert pred[0.3] < pred[1.0] < pred[3.0]
    assert ideal[0.3] > ideal[1.0] > ideal[3.0]
    for n in (1.0, 3.0):  # and the ideal model is far off: the acceptance, as written, is not met
        assert ideal[n] < 0.75 * peaks[n], n


@pytest.mark.e2e
async def test_fast_motors_fall_in_the_lag_inclusive_band(tmp_path):
    # The emulator and the app both fly config/vehicles/quad_x_fast_motors.toml (2 ms motors), N = 3 (the most
    # sensitive body; one flight to keep the file short). The peak drops from 0.17-0.31 rad (20 ms motors) to
    # about 0.066 rad, still above the ideal 0.044: the sensor's 100 Hz sample-and-hold, the 250 Hz loop and the
    # link remain. With the motors this fast the onset is too short to fit the link delay (the rate peaks at
    # ~0.3 rad/s), so the flight is checked against the prediction's band for a link delay between 0 and two of
    # the emulator's I/O batches (docs/impulse.md).
    n = 3.0
    peak, tlog, _ = await _flight(tmp_path, n, "config/vehicles/quad_x_fast_motors.toml")
    sensor, loop = flight_sample_times(tlog)
    lo = lag_inclusive_peak(n, sensor, loop, 0.0, FAST)
    hi = lag_inclusive_peak(n, sensor, loop, 2.0 * EMULATOR_TICK * SPEEDUP, FAST)
    ideal = model_peak_roll(n, desired_body(n).damping_rot[0][0], KP)
    slow = lag_inclusive_peak(n, sensor, loop, 0.0, VEHICLE)
    print(f"fast motors, N = {n}: flight {peak:.4f} rad, lag-inclusive {lo:.4f}..{hi:.4f} (link 0.."
          f"{2e3 * EMULATOR_TICK * SPEEDUP:.0f} ms), ideal {ideal:.4f}, 20 ms motors with no link delay {slow:.4f}")
    assert (1.0 - TOLERANCE) * lo <= peak <= (1.0 + TOLERANCE) * hi
    # the remaining delays (100 Hz sensor, 250 Hz loop) still keep the flight off the paper's model, and the
    # prediction too, even with no link delay at all
    assert ideal < (1.0 - TOLERANCE) * peak and ideal < lo
    assert peak < (1.0 - TOLERANCE) * slow  # better than the 20 ms motors could do even with no link delay


@pytest.mark.e2e
@pytest.mark.parametrize("output", ["actuator", "torque"])
async def test_roll_impulse_follows_desired_inertia(tmp_path, output):
    # The paper's acceptance as written: peaks within 25 % of N φ̈ + K̄_R φ̇ + K_P φ = τ_e and bigger N → smaller
    # peak, with the 20 ms motors. It needs every delay small (docs/impulse.md): sensor and loop at 1 kHz and the
    # impulse-conserving motor lead. In lockstep the delays are those of the latency model (docs/lockstep.md: the
    # client's compute time, the rate loop at 1 kHz), in simulated time, whatever the machine's load. On PX4 1.13's
    # actuator setpoint and on PX4 main's torque setpoint over Zenoh (the allocator taking it).
    peaks = {}
    for n in (0.3, 1.0, 3.0):  # one after the other: three 1 kHz lockstep flights at once starve a 2-core machine
        got, _, _ = await _flight(tmp_path, n, emulator_args=("--rate-loop-hz", "1000"), output=output,
                                  app_args=("--rate", "1000", "--sensor-rate", "1000", "--motor-lead", "200"))
        want = model_peak_roll(n, desired_body(n).damping_rot[0][0], KP)
        print(f"N = {n}: peak roll {got:.4f} rad (model {want:.4f})")
        peaks[n] = got
        assert got == pytest.approx(want, rel=0.25)
    assert peaks[0.3] > peaks[1.0] > peaks[3.0]


# ------------------------------------------------------------------ the prediction itself, without the emulator
def _grid(period: float, t0: float = PULSE_START - 0.1, t1: float = WINDOW[1], phase: float = 0.0) -> list[float]:
    return [t0 + phase + k * period for k in range(int((t1 - t0) / period) + 1)]


def test_prediction_is_the_ideal_model_when_actuation_is_fast_and_nothing_lags():
    # The lag-inclusive prediction is the paper's model once the lags go: 2 ms motors, sensor and loop every
    # 1 ms, no link delay. Then bigger N gives a smaller peak (paper Fig. 4), within 12 % of the ideal model.
    every_ms = _grid(0.001)
    got = {n: lag_inclusive_peak(n, every_ms, every_ms, 0.0, FAST) for n in (0.3, 1.0, 3.0)}
    for n, peak in got.items():
        assert peak == pytest.approx(model_peak_roll(n, desired_body(n).damping_rot[0][0], KP), rel=0.12), n
    assert got[0.3] > got[1.0] > got[3.0]


def test_prediction_with_20_ms_motors_reverses_the_order_even_with_no_other_delay():
    # The same with the real 20 ms motors: the motor lag alone leaves ~0.02 N m s uncancelled, which the
    # desired body carries with its own N: bigger N, bigger peak.
    every_ms = _grid(0.001)
    got = {n: lag_inclusive_peak(n, every_ms, every_ms, 0.0, VEHICLE) for n in (0.3, 1.0, 3.0)}
    assert got[0.3] < got[1.0] < got[3.0]
    assert got[3.0] > 2.0 * model_peak_roll(3.0, desired_body(3.0).damping_rot[0][0], KP)


def test_prediction_with_the_motor_lead_meets_the_ideal_model_at_1_khz_and_2_ms_of_link():
    # The 20 ms motors with offboard/motor_lead.py (200 rad/s) between the law and the mixer, sensor and loop at
    # 1 kHz, 2 ms of link delay: the paper's ordering and the ideal model within 5 % (what the patch of
    # docs/impulse.md would give the app; 4 ms of link already costs N = 3 about +19 %).
    every_ms = _grid(0.001)
    got = {n: lag_inclusive_peak(n, every_ms, every_ms, 0.002, VEHICLE, lead_bandwidth=200.0)
           for n in (0.3, 1.0, 3.0)}
    for n, peak in got.items():
        assert peak == pytest.approx(model_peak_roll(n, desired_body(n).damping_rot[0][0], KP), rel=0.05), n
    assert got[0.3] > got[1.0] > got[3.0]
