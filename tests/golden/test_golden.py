"""Golden streams: flights recorded with the pre-refactor code give bit-identical setpoints through today's code.

Each file of data/ (format: README.md) holds every input the old app handled (MAVLink frames, or MAVSDK callbacks),
the supervisor's state changes (marks) and every setpoint it computed. The replay
(:mod:`offboard.flight.replay`) feeds the inputs through the real receive path of
:class:`~offboard.vehicle.mavlink_backend.MavlinkBackend` or :class:`~offboard.vehicle.mavsdk_backend.MavsdkBackend`
into a real :class:`~offboard.flight.supervisor.FlightSupervisor` (no socket), applies the marks with the
supervisor's own factories (cycle, task, pre-task), and compares every setpoint bit for bit: its time, its kind,
its values (MAVSDK: the deg/s fields handed to the offboard plugin), whether it was sent; and the failsafes. The one
exception is the actuator controls of the three recordings whose controls went through LAPACK (BLAS_ROUNDED): those
values are compared within a bound of a few ulp argued there; everything else of them is still compared bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import math
import struct
from pathlib import Path
from typing import Any

import pytest

from offboard.config.fly import FlyConfig, add_config_arguments, build_config
from offboard.flight.replay import Marks, MavlinkReplay, MavsdkReplay, Out, Replay
from offboard.tasks.base import LEGACY_REACH
from offboard.vehicle.mavsdk_backend import attitude_rate_deg

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
FILES = sorted((HERE / "data").glob("*.jsonl.gz"))
MAVLINK_FILES = [f for f in FILES if not f.name.startswith("mavsdk_")]
MAVSDK_FILES = [f for f in FILES if f.name.startswith("mavsdk_")]
MAVSDK_TYPES = {"mavsdk_neutral": "neutral_rates", "mavsdk_rates": "rates", "mavsdk_neutralise": "neutralise"}


def load(path: Path) -> list[dict[str, Any]]:
    with gzip.open(path, "rt") as fh:
        return [json.loads(line) for line in fh]


def bits(values: list[float] | tuple[float, ...]) -> bytes:
    return b"".join(struct.pack("<d", float(v)) for v in values)


def config(header: dict[str, Any], tmp: Path) -> FlyConfig:
    """The flight's configuration as recorded: its argv over the shipped files *of the recording commit*.

    Two defaults of those files changed since (issue 12) and are put back as they were: the reach rule (raw
    samples within 0.1 m and 0.2 m/s for 1 s, no timeout: :data:`~offboard.tasks.base.LEGACY_REACH`) and the
    vehicle file's rate loop, which had no dead time (so the rate conversion's dead-time compensation is off).
    """
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    cfg = build_config(p.parse_args(["--connect", "udpout://127.0.0.1:9", *header["argv"], "--log-dir", str(tmp)]))
    return dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, reach=LEGACY_REACH),
                               airframe=dataclasses.replace(cfg.airframe, **RECORDED_RATE_LOOP))


RECORDED_RATE_LOOP = {"rate_time_constants_px4": (0.075, 0.075, 0.4),
                      "rate_time_constants_ardupilot": (0.03, 0.03, 0.15),
                      "rate_dead_times_px4": (0.0, 0.0, 0.0), "rate_dead_times_ardupilot": (0.0, 0.0, 0.0),
                      "rate_gains_px4": (1.0, 1.0, 1.0), "rate_gains_ardupilot": (1.0, 1.0, 1.0)}
"""config/vehicles/quad_x.toml's [rate_loop] at the recording commit 2baab24 (lag only, no dead time, no gains)."""


def marks(ev: dict[str, Any]) -> Marks:
    pre = ev["pre_task"]
    return Marks(phase=ev["phase"], sending=ev["sending"], task_started=ev["task_started"],
                 task_created=ev["task_created"], personality=ev["personality"], home_z=ev["home_z"],
                 pre_task=(tuple(pre["p0"]), pre["yaw"]) if pre is not None else None,
                 thrust_model_hover=ev.get("thrust_model_hover"), expected_mode=ev["expected_mode"],
                 armed_in_task=ev.get("armed_in_task"), sysid=ev.get("sysid"))


def run(r: Replay, events: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[str]]:
    """Apply every event in file order; the recorded outs and dispatch failsafes."""
    want_outs: list[dict[str, Any]] = []
    want_failsafes: list[str] = []
    for ev in events[1:]:
        kind = ev["kind"]
        if kind == "mark":
            r.mark(marks(ev))
        elif kind == "msg":
            assert isinstance(r, MavlinkReplay)
            msgs = r.decode(bytes.fromhex(ev["buf"]))
            assert len(msgs) == 1
            r.feed(msgs[0], ev["local"])
        elif kind == "cb":
            assert isinstance(r, MavsdkReplay)
            r.callback(ev["name"], [tuple(a) if isinstance(a, list) else a for a in ev["args"]], ev["local"])
        elif kind == "out":
            want_outs.append(ev)
        elif kind == "failsafe":
            if ev.get("source") == "timer":
                r.timer_failsafe(ev["reason"])
            else:
                want_failsafes.append(ev["reason"])
    r.close()
    return want_outs, want_failsafes


EPS = 2.0**-52
"""ulp of 1.0: the scale of the actuator controls (roll, pitch, yaw in [−1, 1], thrust in [0, 1])."""

# Recordings whose actuator controls went through LAPACK: name -> bound on |control − recorded| (normalised).
#
# Why: the recording code built the mixer's allocation as np.linalg.pinv of the rotor effectiveness (an SVD) and
# the mixer's inverse by np.linalg.inv (an LU), both in LAPACK, whose result depends on the BLAS kernel the CPU
# picks (OPENBLAS_CORETYPE). Today's ActuatorMixer computes the same two 4 × 4 matrices by Gauss–Jordan in plain
# floats (offboard/physics/smallmat.py) and applies them per cycle in the order of the recording kernel's dgemv,
# so on any CPU it gives one result. That result differs from the recording only through the matrices' last bits:
# the recorded SVD left entries up to 10 ulp off the exact ±0.25, ±1.7677714059439547 and ±15.625 (e.g.
# 0.2499999999999998, 1.7677714059439569), the LU inverse up to 7 ulp off ±0.25 and ±0.35355339059327373, where
# Gauss–Jordan gives those values to the last bit. Measured: replayed with the recording kernel's (SkylakeX)
# LAPACK matrices put back, today's code gives every recorded bit of all three files; with its own matrices, the
# differences below.
#
# From which operations, and the bound:
# * The mixer alone (hover; the slide with the observer, which reads the commanded controls back through
#   ActuatorMixer.wrench): controls = M⁻¹ F⁻¹(A w / T_max), two 4 × 4 products whose matrices differ by the
#   entries' relative errors above (≤ 10 ulp each, of opposite signs across a row: they largely cancel) acting on
#   motor commands ≤ 1. Measured: ≤ 1.0 eps in the hover, ≤ 1.5 eps in the slide before the push (after it
#   HEADING_FRAME's own bound applies). Bound 4 eps: above the measured by the rounding of one more 4-term sum
#   (each of the two products rounds 4 terms of magnitude ≤ 0.36 × 1), far below any change of behaviour.
# * With the 1 kHz motor-lag lead (offboard/output/motor_lead.py), the lead's undelivered impulse D integrates the
#   mixer's *achieved* torque, whose difference δτ per step is ~2 eps × |τ̄| while the mixer saturates, and feeds
#   it back with the gain k = ω_c² T_m = 200² × 0.02 = 800 1/s. Over the recording's longest saturated stretch
#   (the 1 N m pulse's onset, 7.301–7.365 s, T_s = 64 ms) that is k T_s δτ ∂c/∂τ̄ = 800 × 0.064 × 2 × 1.07 N m ×
#   0.5 / (N m) ≈ 55 eps of the roll control on leaving saturation, on top of the mixer's 4 eps. Measured: 55 eps
#   (at 7.365 s), ≤ 3.5 eps everywhere else. Bound 64 eps.
BLAS_ROUNDED: dict[str, float] = {
    "px4_113_hover_actuator": 4 * EPS,
    "px4_113_slide_observer_actuator": 4 * EPS,
    "px4_113_impulse_actuator_lead_1khz": 64 * EPS,
}


def mavlink_differs(got: Out, want: dict[str, Any], bound: float = 0.0) -> bool:
    """Whether a replayed MAVLink setpoint differs from the recorded one: its stamp, kind, sent flag and values bit
    for bit; with ``bound`` > 0 an actuator setpoint's four controls within ``bound`` instead (BLAS_ROUNDED)."""
    wv = want["values"]
    if got.kind == "actuator":
        assert wv[4:] == [0.0, 0.0, 0.0, 0.0]
        wv = wv[:4]
    if bound > 0.0 and want["type"] == "actuator":
        values_differ = len(got.values) != 4 or max(abs(a - b) for a, b in zip(got.values, wv, strict=True)) > bound
    else:
        values_differ = bits(got.values) != bits(wv)
    return (bits([got.t]) != bits([want["t"]]) or got.type != want["type"] or values_differ
            or got.sent != want["sent"])


def mavsdk_differs(got: Out, want: dict[str, Any]) -> bool:
    if got.sent:  # what MAVSDK was handed; its deg/s are the backend's own conversion of the cycle's rad/s
        assert got.handed is not None
        handed = got.handed
        if got.kind != "neutralise":
            assert bits(handed) == bits(attitude_rate_deg(got.values[:3], got.values[3]))
    else:
        assert got.handed is None
        handed = attitude_rate_deg(got.values[:3], got.values[3])
    return (bits([got.t]) != bits([want["t"]]) or got.type != MAVSDK_TYPES[want["type"]]
            or bits(handed) != bits(want["values"]) or got.sent != want["sent"])


# Recordings whose flight a later, deliberate change ends differently: name -> what the app now says instead.
# px4_113_slide_observer_actuator: the recorded vehicle ran on at 0.54-0.58 m/s (estimate) through push and stop
# (0.5 m slid of 0.3); the slide's x-speed bound now holds in every phase in contact, so the app aborts to its hold
# at 9.18 s, where the filtered speed passes 0.5 m/s.
DIVERGES = {"px4_113_slide_observer_actuator": "abort: x speed"}

# Slides whose in-contact tilt is now taken in the body's heading frame (its actual yaw: issue 12, the PX4-like
# slides whose yaw the contact turned by up to 80 degrees): bit for bit until the push (the actuator one's controls
# within BLAS_ROUNDED's bound), then every stamp, kind and sent flag, and every value within the bound. The recorded
# flights kept their yaw, so the rotation changes the rounding only (measured 3.3e-15 and 4.2e-18; the first
# includes BLAS_ROUNDED's matrices). name -> bound (actuator controls; rad/s and normalised thrust).
HEADING_FRAME: dict[str, float] = {"px4_113_slide_observer_actuator": 1e-12, "px4_slide_observer_rates": 1e-12}

# Recordings with --wrench sensor and a dead time in the vehicle file, whose torque -> rate conversion changed on
# purpose (issue 12, docs/dead-time.md "A held body"): the sensed external torque and the replica's E/T_i enter the
# dead-time prediction, and the steady-torque trim runs. name -> (phase, tolerance [rad/s], outcome). An open-loop
# replay cannot say whether the new rates are better (the recorded body answered the old ones); it asserts what is
# unchanged: every stamp, kind, sent flag and thrust bit for bit, the rates bit for bit before the task (the
# pre-task stream) and within the tolerance until ``phase`` (free flight: the sensor reads no torque and the
# change is at rounding level, measured 2.4e-15 rad/s in the goto), the same failsafes and the same outcome. From
# the approach's contact on the rates differ by up to 1.2 rad/s (measured, pitch, in the slide).
CONVERSION_CHANGED = {"px4_slide_sensor": ("approach", 1e-12, "task slide: complete")}

# Recordings in rates mode without a wrench source and with a steady-torque trim in the vehicle file
# (``torque_trim_free_flight``, 2 1/s, issue 12, docs/dead-time.md "The steady torque"): the trim now runs in free
# flight too, from the task's first cycle on. Asserted as for CONVERSION_CHANGED: every stamp, kind, sent flag and
# thrust bit for bit, the rates bit for bit before the task, the same failsafes and outcome; and the rates from the
# task on within the bound [rad/s], about twice the difference measured: at rounding level in the hovers (the
# recorded loop delivered what was asked), 0.022 rad/s in the steps, 0.046 rad/s with the in-flight parameter
# changes. name -> (bound, outcome).
FREE_FLIGHT_TRIM: dict[str, tuple[float, str | None]] = {
    "ardupilot_hover_rates": (1e-12, None),
    "px4_failsafe_nan_attitude": (1e-12, "failsafe: non-finite ATTITUDE (euler (nan, 0.0, 0.0), "
                                         "rates (0.0, 0.0, 0.0))"),
    "px4_failsafe_stale_position": (1e-12, "failsafe: stale LOCAL_POSITION_NED (64 ms old, limit 60 ms)"),
    "px4_hover_param_sets": (0.1, None),
    "px4_hover_rates": (1e-12, None),
    "px4_land_from_air": (1e-12, "task land: landed"),
    "px4_step": (0.05, "task step: complete"),
    "mavsdk_ardupilot_hover": (1e-12, None),
    "mavsdk_px4_hover": (1e-12, None),
    "mavsdk_px4_step": (0.05, "task step: complete"),
}


def _same_stream_within(got: Out, want: dict[str, Any], sent: Any, want_type: str, bound: float) -> float:
    """Assert ``got`` has the recorded stamp, kind and sent flag and ``sent`` (what went out of its values) is within
    ``bound`` of the recorded values, value by value (the recorded actuator rows' unused controls are ignored);
    returns the largest difference."""
    assert bits([got.t]) == bits([want["t"]]) and got.type == want_type and got.sent == want["sent"], got.t
    d = max(abs(a - b) for a, b in zip(sent, want["values"], strict=False))
    assert d <= bound, (got.t, d)
    return d


def _assert_conversion_changed(r: MavlinkReplay | MavsdkReplay, want_outs: list[dict[str, Any]],
                               want_failsafes: list[str], name: str, mavsdk: bool = False) -> None:
    """CONVERSION_CHANGED and FREE_FLIGHT_TRIM's assertions; with ``mavsdk`` on what MAVSDK was handed (deg/s)."""
    if name in FREE_FLIGHT_TRIM:
        bound, outcome = FREE_FLIGHT_TRIM[name]
        phase, tol = None, bound
    else:
        phase, tol, outcome = CONVERSION_CHANGED[name]
    assert r.sup.stop_reason == outcome, (name, r.sup.stop_reason)
    if mavsdk:
        tol = math.degrees(tol)
    phases = r.sup.stats.extra["phases"]
    t_task = phases[0][0] if phases else math.inf
    t_free = math.inf if phase is None else next(t for t, ph in phases if ph == phase)
    worst = 0.0
    assert len(r.outs) == len(want_outs)
    n_before = 0
    for g, w in zip(r.outs, want_outs, strict=True):
        if mavsdk:
            sent = g.handed if g.handed is not None else attitude_rate_deg(g.values[:3], g.values[3])
            want_type = MAVSDK_TYPES[w["type"]]
        else:
            sent, want_type = g.values, w["type"]
        assert bits(sent[3:]) == bits(w["values"][3:]), f"thrust at t = {g.t}"
        if g.t < t_task:
            n_before += 1
            assert bits([g.t]) == bits([w["t"]]) and g.type == want_type and g.sent == w["sent"]
            assert bits(sent[:3]) == bits(w["values"][:3]), f"before the task, t = {g.t}"
        else:
            d = _same_stream_within(g, w, sent[:3], want_type, tol if g.t < t_free else math.inf)
            if g.t < t_free:
                worst = max(worst, d)
    print(f"{name}: largest rate difference in the task {worst:.3g} {'deg/s' if mavsdk else 'rad/s'}")
    assert n_before > 400 or (name in FREE_FLIGHT_TRIM and len(want_outs) > 400)  # a flight begun in the air
    assert r.failsafes == want_failsafes


@pytest.mark.parametrize("path", MAVLINK_FILES, ids=lambda p: p.name.split(".")[0])
def test_mavlink_stream_gives_the_recorded_setpoints(path: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)  # the recorded argv names repository-relative files (tests/golden/inputs/...)
    events = load(path)
    header = events[0]
    assert header["kind"] == "header" and header["version"] == 1 and header["backend"] == "mavlink"
    r = MavlinkReplay(config(header, tmp_path))
    r.open_csv(tmp_path / "replay.csv")
    want_outs, want_failsafes = run(r, events)
    name = path.name.split(".")[0]
    if name in CONVERSION_CHANGED or name in FREE_FLIGHT_TRIM:
        _assert_conversion_changed(r, want_outs, want_failsafes, name)
        return
    if name in DIVERGES:  # a behaviour changed on purpose: bit for bit until the cycle it acts, then its outcome
        reason = DIVERGES[name]
        assert reason in (r.sup.stop_reason or ""), r.sup.stop_reason
        t_new = next(t for t, ph in r.sup.stats.extra["phases"] if ph == "hold")  # the abort's first cycle
        got = [o for o in r.outs if o.t < t_new]
        want_outs = want_outs[:len(got)]
        assert len(got) > 400 and want_outs[-1]["t"] < t_new and r.outs[len(got)].t == t_new
    else:
        got = r.outs
    assert len(got) == len(want_outs)
    t_push = math.inf
    if name in HEADING_FRAME:
        t_push = next(t for t, ph in r.sup.stats.extra["phases"] if ph == "push")
        bound = HEADING_FRAME[name]
        worst = max((_same_stream_within(g, w, g.values, w["type"], bound)
                     for g, w in zip(got, want_outs, strict=True) if g.t >= t_push), default=0.0)
        print(f"{name}: largest setpoint difference in contact {worst:.3g}")
    bound = BLAS_ROUNDED.get(name, 0.0)
    mismatches = [(i, g, w) for i, (g, w) in enumerate(zip(got, want_outs, strict=True))
                  if g.t < t_push and mavlink_differs(g, w, bound)]
    assert not mismatches, f"{len(mismatches)} of {len(want_outs)} setpoints differ; first: {mismatches[0]}"
    if bound > 0.0:
        worst = max(max(abs(a - b) for a, b in zip(g.values, w["values"][:4], strict=True))
                    for g, w in zip(got, want_outs, strict=True) if g.t < t_push and w["type"] == "actuator")
        print(f"{name}: largest control difference {worst / EPS:.3g} eps (bound {bound / EPS:g} eps)")
    assert r.failsafes == want_failsafes
    assert len(want_outs) > 400


@pytest.mark.parametrize("path", MAVSDK_FILES, ids=lambda p: p.name.split(".")[0])
def test_mavsdk_stream_gives_the_recorded_setpoints(path: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    events = load(path)
    header = events[0]
    assert header["kind"] == "header" and header["version"] == 1 and header["backend"] == "mavsdk"
    r = MavsdkReplay(config(header, tmp_path))
    r.open_csv(tmp_path / "replay.csv")
    want_outs, want_failsafes = run(r, events)
    assert len(r.outs) == len(want_outs)
    name = path.name.split(".")[0]
    if name in FREE_FLIGHT_TRIM:
        _assert_conversion_changed(r, want_outs, want_failsafes, name, mavsdk=True)
        return
    mismatches = [(i, g, w) for i, (g, w) in enumerate(zip(r.outs, want_outs, strict=True)) if mavsdk_differs(g, w)]
    assert not mismatches, f"{len(mismatches)} of {len(want_outs)} setpoints differ; first: {mismatches[0]}"
    assert r.failsafes == want_failsafes
    assert sum(o.sent for o in r.outs) == len(r.sup.handed)  # every setpoint that left was handed to MAVSDK
    assert len(want_outs) > 400


def test_the_bound_of_blas_rounded_recordings_still_catches_a_change() -> None:
    """mavlink_differs with a bound: controls within it pass; one beyond it, or any other field changed, does not."""
    want = {"t": 4.001, "type": "actuator", "values": [0.0, 2.2e-16, 0.0, 0.7155, 0.0, 0.0, 0.0, 0.0], "sent": True}
    bound = BLAS_ROUNDED["px4_113_hover_actuator"]

    def out(values: tuple[float, ...], t: float = 4.001, sent: bool = True) -> Out:
        return Out(t, "actuator", False, values, sent, None)

    near = (bound, 2.2e-16 - bound, 0.0, 0.7155)
    assert mavlink_differs(out(near), want) and not mavlink_differs(out(near), want, bound)
    assert mavlink_differs(out((2.0 * bound, 2.2e-16, 0.0, 0.7155)), want, bound)
    assert mavlink_differs(out((0.0, 2.2e-16, 0.0, 0.7155), t=4.002), want, bound)
    assert mavlink_differs(out((0.0, 2.2e-16, 0.0, 0.7155), sent=False), want, bound)
    neutral = {"t": 1.0, "type": "neutral_actuator", "values": [0.0] * 8, "sent": True}
    assert mavlink_differs(Out(1.0, "actuator", True, (-0.0, 0.0, 0.0, 0.0), True, None), neutral, bound)  # bits

