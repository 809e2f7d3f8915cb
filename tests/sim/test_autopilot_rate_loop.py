"""The emulated autopilot's mixer and rate loop: PX4's mix, and each axis's 63 % rise time per personality.

The rise times are ground truth for the app's identification tests: the emulator's full chain (rate PID at
500 Hz, PX4 mixer, rotors with their 20 ms lag, RK4 rigid body at 1 kHz) is stepped in process, hovering, and a
0.2 rad/s rate step is applied on one axis at a time.
"""

from __future__ import annotations

import math

import pytest

from offboard.config.airframe import load_airframe
from sim.autopilot.control import Mixer
from sim.emulator.config import EmulatorConfig
from sim.emulator.emulator import Emulator
from sim.emulator.world import World

AF = load_airframe("config/vehicles/quad_x.toml")
TARGETS = {"px4": AF.rate_rise_times("px4"), "ardupilot": AF.rate_rise_times("ardupilot")}  # ideal: dead + lag


def test_mixer_is_px4_4001_mix() -> None:
    m = Mixer(AF)
    s = math.sqrt(0.5)
    expected = [[-s, s, 1, 1], [s, -s, 1, 1], [s, s, -1, 1], [-s, -s, -1, 1]]
    for row, exp in zip(m.columns.tolist(), expected, strict=True):
        assert row == pytest.approx(exp, abs=1e-5)
    assert m.unit_roll == pytest.approx(2.0, rel=1e-4)
    assert m.unit_yaw == pytest.approx(0.32, rel=1e-6)
    assert m.unit_thrust == pytest.approx(20.0)
    assert m.hover_thrust(AF.mass, AF.gravity) == pytest.approx(0.4905)


def test_mixer_saturation_keeps_roll_and_gives_yaw_what_is_left() -> None:
    m = Mixer(AF)
    x, u = m.mix(0.5, 0.0, 1.0, 0.5)
    assert all(0.0 <= v <= 1.0 for v in x)
    # roll kept: right motors (1 FR, 4 RR) lower than left (2 RL, 3 FL) by 2 * 0.707 * 0.5
    assert (u[1] + u[2]) - (u[0] + u[3]) == pytest.approx(2 * 2 * math.sqrt(0.5) * 0.5, rel=1e-6)
    x0, _ = m.mix(0.0, 0.0, 0.0, 0.0)
    assert x0 == [0.0, 0.0, 0.0, 0.0]


def _hovering(autopilot: str, ideal: bool = True) -> Emulator:
    emu = Emulator(EmulatorConfig(autopilot=autopilot, gcs=None, ideal=ideal),
                   world=World(start_position=(0.0, 0.0, -5.0)))
    ap = emu.ap
    ap.boot = type(ap.boot)(0.0, 0.0, 0.0)
    if autopilot == "ardupilot":
        ap.params.set("GUID_OPTIONS", 8)  # raw thrust: the collective is what we send
        assert ap.switch_number(20, 0.0)[0] == 0  # GUIDED_NOGPS
    assert ap.arm(True, True, 0.0)[0] == 0
    return emu


def _drive(emu: Emulator, rates: tuple[float, float, float], until: float, record: int | None = None) -> list:
    ap = emu.ap
    out = []
    hover = ap.true_hover
    while emu.t < until:
        if emu.k % 10 == 0:
            ap.attitude_target(128, (1.0, 0.0, 0.0, 0.0), rates, hover, (0.0, 0.0, 0.0), emu.t)
            if ap.name == "px4" and ap.mode != "OFFBOARD" and ap.stream_count >= 2:
                assert ap.switch("OFFBOARD", emu.t)[0] == 0
        emu.step()
        if record is not None:
            out.append((emu.t, emu.body.flat[10 + record]))
    return out


def rise_time(autopilot: str, axis: int, step: float = 0.2, ideal: bool = True) -> float:
    """63 % rise time [s] of body rate ``axis`` for a ``step`` [rad/s] from hover (the emulator's ground truth)."""
    emu = _hovering(autopilot, ideal)
    _drive(emu, (0.0, 0.0, 0.0), 1.0)
    w0 = emu.body.flat[10 + axis]
    t0 = emu.t
    rates = [0.0, 0.0, 0.0]
    rates[axis] = step
    trace = _drive(emu, tuple(rates), t0 + 2.0, record=axis)  # type: ignore[arg-type]
    level = w0 + 0.632 * (step - w0)
    prev_t, prev_w = t0, w0
    for t, w in trace:
        if w >= level:
            return prev_t + (level - prev_w) / (w - prev_w) * (t - prev_t) - t0
        prev_t, prev_w = t, w
    return math.inf


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rate_step_rise_time_matches_the_personality(autopilot: str, axis: int) -> None:
    tr = rise_time(autopilot, axis)
    target = TARGETS[autopilot][axis]
    print(f"{autopilot} axis {'rpy'[axis]}: 63 % rise time {tr:.4f} s (target {target} s)")
    assert tr == pytest.approx(target, rel=0.15)


def test_yaw_is_about_five_times_slower_than_roll_on_px4() -> None:
    assert 3.5 < rise_time("px4", 2) / rise_time("px4", 0) < 7.0


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("axis", [0, 2])
def test_the_realistic_loop_rises_after_its_dead_time_and_lag(autopilot: str, axis: int) -> None:
    """The realistic world's true rate (the plant's) reaches 63 % after its delay line (config/realworld: dead time
    − pipeline) and its loop's two-point dead time and lag (what identify sees end to end is tested in e2e)."""
    from offboard.config.paths import config_dir
    from sim.sensors import load_real_world

    rw = load_real_world(config_dir() / "realworld" / f"{autopilot}.toml")
    built = rw.rate_loop()
    assert built is not None
    loop_lag, line = built
    tr = rise_time(autopilot, axis, ideal=False)
    shape = _hovering(autopilot, ideal=False).ap.rate_ctrl.shape_dead_times[axis]  # the loop's own two-point dead time
    expected = line[axis] + shape + loop_lag[axis]  # the plant's 63 % rise: delay line + the loop's dead time + lag
    print(f"{autopilot} axis {'rpy'[axis]}: realistic 63 % rise {tr:.4f} s (expected {expected:.4f} s)")
    assert tr == pytest.approx(expected, rel=0.12)
