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


def rise_time(autopilot: str, axis: int, step: float = 0.2, ideal: bool = True, emu: Emulator | None = None) -> float:
    """63 % rise time [s] of body rate ``axis`` for a ``step`` [rad/s] from hover (the emulator's ground truth);
    ``emu``: an armed emulator to step instead of :func:`_hovering`'s."""
    emu = emu if emu is not None else _hovering(autopilot, ideal)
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


# ---------------------------------------------------- PX4's own yaw rate loop (config/realworld/px4_sih.toml)
SIH = "config/vehicles/px4_sih_quad.toml"
PX4_YAW = (0.2, 0.1, 1.0, 0.3, 2.0)  # MC_YAWRATE_P, _I, _K, MC_YR_INT_LIM, MC_YAW_TQ_CUTOFF [Hz]


def _px4_yaw(gains=PX4_YAW, h: float = 0.002):
    from sim.autopilot.control import PX4YawRate, RateController

    base = RateController(AF, (0.05, 0.05, 0.4), 0.001, 2, dead_times=(0.0, 0.0, 0.0))
    return PX4YawRate(base, 0.4, h, gains), base


def test_px4_yaw_rate_is_px4s_rate_control_then_its_yaw_torque_filter() -> None:
    # PX4 main: torque = K (P e + ∫), the integral updated after the output; then the yaw AlphaFilter at 2 Hz
    loop, base = _px4_yaw()
    twin, _ = _px4_yaw()
    h, e = 0.002, 0.5
    alpha = h / (1.0 / (2.0 * math.pi * 2.0) + h)
    f = 1.0 - (e / math.radians(400.0)) ** 2
    out = integ = 0.0
    for _ in range(50):
        tx, ty, tz = loop.update((0.1, -0.2, e), (0.0, 0.0, 0.0))
        out += alpha * (0.2 * e + integ - out)  # the output uses the integral of before this step
        integ = min(integ + f * 0.1 * e * h, 0.3)
        assert tz == pytest.approx(out * 0.4, rel=1e-12)
        assert (tx, ty) == twin.base.update((0.1, -0.2, e), (0.0, 0.0, 0.0))[:2]  # roll, pitch: the base loop's
    assert loop.integ == pytest.approx(integ, rel=1e-12)
    loop.reset()
    assert loop.integ == loop.out == 0.0 and all(a.integ == 0.0 for a in base.axes)


def test_px4_yaw_rate_integrator_clamps_fades_with_the_error_and_waits_on_the_ground() -> None:
    loop, _ = _px4_yaw((0.2, 10.0, 1.0, 0.3, 0.0))  # no filter: the output is K (P e + ∫) at once
    for _ in range(2000):
        loop.update((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    assert loop.integ == pytest.approx(0.3)  # MC_YR_INT_LIM
    assert loop.update((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))[2] == pytest.approx((0.2 + 0.3) * 0.4)
    loop.reset()
    loop.update((0.0, 0.0, math.radians(450.0)), (0.0, 0.0, 0.0))  # past 400°/s PX4's integrator factor is 0
    assert loop.integ == 0.0
    loop.update((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), integrate=False)  # landed: no integration
    assert loop.integ == 0.0


def _sih_hovering(world: str) -> Emulator:
    emu = Emulator(EmulatorConfig(autopilot="px4", px4_version="main", gcs=None, vehicle=SIH,
                                  real_world=f"config/realworld/{world}.toml"),
                   world=World(start_position=(0.0, 0.0, -5.0)))
    emu.ap.boot = type(emu.ap.boot)(0.0, 0.0, 0.0)
    assert emu.ap.arm(True, True, 0.0)[0] == 0
    return emu


def test_on_the_sih_quad_px4s_own_yaw_loop_rises_as_the_sitl_measured() -> None:
    """PX4 main's SIH quad (config/vehicles/px4_sih_quad.toml: 50 ms rotors): with px4_sih.toml's yaw, PX4's own
    P + I behind its 2 Hz yaw-torque filter, the plant's yaw rate rises to 63 % within 15 % of the 0.4 s the
    SITL showed (config/realworld/px4.toml; end to end, so a little more than the plant's own). px4.toml's
    loop, a PI calibrated to the lag, is a third slower there and starts four times faster in its first 50 ms
    (no filter: the gain it lacks is what left the real PX4's 0.99 of the asked yaw acceleration at 0.79).
    Roll is the same loop in both."""
    got = {}
    for world in ("px4", "px4_sih"):
        emu = _sih_hovering(world)
        _drive(emu, (0.0, 0.0, 0.0), 1.0)
        t0 = emu.t
        trace = _drive(emu, (0.0, 0.0, 0.2), t0 + 0.05, record=2)
        got[world] = (rise_time("px4", 2, emu=_sih_hovering(world)), rise_time("px4", 0, emu=_sih_hovering(world)),
                      trace[-1][1])
        print(f"{world}: yaw 63 % rise {got[world][0]:.4f} s, roll {got[world][1]:.4f} s, yaw rate after 50 ms "
              f"{got[world][2]:.4f} rad/s ({type(emu.ap.rate_ctrl).__name__})")
    assert got["px4_sih"][0] == pytest.approx(0.4, rel=0.15)
    assert got["px4"][0] > 1.2 * got["px4_sih"][0]
    assert got["px4"][2] > 3.0 * got["px4_sih"][2] > 0.0
    assert got["px4"][1] == pytest.approx(got["px4_sih"][1], rel=1e-4)  # roll: the same loop (yaw couples in 1e-8)
