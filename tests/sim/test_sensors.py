"""The reported estimate (noise, latency, wander), the F/T sensor, scripted wrenches and the real boot stages."""

from __future__ import annotations

import math
import random
import statistics

import pytest

from offboard.link.mavlink import MavlinkCodec
from sim.autopilot.core import Result
from sim.emulator.world import World
from sim.sensors import Estimator, ForceTorqueSensor, SensorParams
from tests.sim.inproc import make, run

TRUTH = ((1.0, 2.0, -3.0), (0.1, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.1))


def test_estimate_is_the_truth_when_everything_is_off() -> None:
    e = Estimator(SensorParams(), random.Random(0))
    est = e.update(0.0, *TRUTH)
    assert (est.position, est.velocity, est.quaternion, est.rates) == TRUTH


def test_wander_has_the_requested_spread_and_is_slow() -> None:
    e = Estimator(SensorParams(wander=0.7, wander_tau=5.0), random.Random(1))
    xs = []
    for k in range(200_000):  # 400 s at 500 Hz
        xs.append(e.update(k * 0.002, *TRUTH).position[0] - 1.0)
    assert statistics.pstdev(xs) == pytest.approx(0.7, rel=0.25)
    lag = 500  # 1 s: still strongly correlated (a slow drift, not noise)
    m = statistics.fmean(xs)
    num = sum((a - m) * (b - m) for a, b in zip(xs, xs[lag:], strict=False))
    den = sum((a - m) ** 2 for a in xs)
    assert num / den == pytest.approx(math.exp(-1.0 / 5.0), abs=0.1)


def test_latency_delays_the_estimate() -> None:
    e = Estimator(SensorParams(latency=0.1), random.Random(0))
    for k in range(100):
        t = k * 0.002
        est = e.update(t, (t, 0.0, 0.0), *TRUTH[1:])
    assert est.position[0] == pytest.approx(0.198 - 0.1, abs=0.0021)


def test_noise_is_bounded_and_quaternion_stays_unit() -> None:
    e = Estimator(SensorParams.noisy(), random.Random(2))
    for k in range(1000):
        est = e.update(k * 0.002, *TRUTH)
        assert abs(math.sqrt(sum(v * v for v in est.quaternion)) - 1.0) < 1e-9
        assert abs(est.position[2] + 3.0) < 0.1


def test_ft_sensor_passes_the_tip_force_and_adds_noise_only_if_asked() -> None:
    assert ForceTorqueSensor(0.0, random.Random(0)).measure((1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    noisy = ForceTorqueSensor(0.05, random.Random(0)).measure((1.0, 2.0, 3.0))
    assert noisy != (1.0, 2.0, 3.0, 0.0, 0.0, 0.0) and abs(noisy[2] - 3.0) < 0.3


def test_bad_sensor_parameters_are_refused() -> None:
    for kw in ({"wander": -1.0}, {"latency": 5.0}, {"rate_noise": math.nan}, {"wander_tau": 0.0}):
        with pytest.raises(ValueError):
            SensorParams(**kw)


def test_scripted_roll_impulse_disturbs_and_hold_recovers() -> None:
    world = World(wrench_tables=({"kind": "pulse", "start": 5.0, "duration": 1.0, "torque_body": [1.0, 0.0, 0.0]},))
    emu = make("px4", world=world)
    run(emu, 0.6)
    emu.ap.takeoff(math.nan, emu.home[2], emu.t)
    emu.ap.arm(True, False, emu.t)
    run(emu, 4.9 - emu.t)
    worst = 0.0
    while emu.t < 6.5:
        run(emu, 0.01)
        worst = max(worst, abs(emu.body.state.euler()[0]))
    assert math.degrees(worst) > 3.0  # 1 N m against a rate loop that can give ~1.4 N m: a visible kick
    run(emu, 4.0)
    assert abs(math.degrees(emu.body.state.euler()[0])) < 1.0


@pytest.mark.parametrize(("autopilot", "armable"), [("px4", 5.0), ("ardupilot", 22.0)])
def test_real_boot_stages(autopilot: str, armable: float) -> None:
    emu = make(autopilot, real_boot=True)
    run(emu, armable - 0.2)
    assert emu.ap.arm(True, False, emu.t)[0] != Result.ACCEPTED
    run(emu, 0.4)
    if autopilot == "ardupilot":
        assert emu.ap.switch_number(1 + 19, emu.t)[0] == Result.ACCEPTED  # GUIDED_NOGPS
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED
    lpos = emu.build(MavlinkCodec(1, 1).mav, "LOCAL_POSITION_NED")
    assert (lpos is None) == (autopilot == "ardupilot")  # ArduPilot SITL: local position only from ~37 s


def test_tool_load_maps_a_tip_force_to_the_cog_by_eq_46() -> None:
    from offboard.physics.rotations import quat_from_euler
    from sim.emulator.world import ToolLoad

    load = ToolLoad(lambda t, x, v, q, w: ((0.0, 0.0, 2.0), (0.1, 0.0, 0.0)), (0.2, 0.0, -0.2))
    level = (1.0, 0.0, 0.0, 0.0)
    f, tau = load(0.0, (0, 0, 0), (0, 0, 0), level, (0, 0, 0))
    assert f == (0.0, 0.0, 2.0)
    assert tau == pytest.approx((0.1, -0.4, 0.0))  # c + d x f = (0.1, 0, 0) + (0.2, 0, -0.2) x (0, 0, 2)
    q = quat_from_euler((0.0, 0.0, math.pi / 2))  # yawed 90 deg: a world force along x is body -y
    tip_f, tip_c = ToolLoad(lambda *a: ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), (0.2, 0.0, -0.2)).at_tip(
        0.0, (0, 0, 0), (0, 0, 0), q, (0, 0, 0))
    assert tip_f == pytest.approx((0.0, -1.0, 0.0), abs=1e-12) and tip_c == (0.0, 0.0, 0.0)
