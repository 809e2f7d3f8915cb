"""PX4's Zenoh side end to end: a real Zenoh router in the test process (tests/sim/emulator/zenoh/router.py), the
real emulator started on loopback with ``--zenoh`` (a free port, never 7447), waited for by its ready line.

The flights run in lockstep over Zenoh: the test answers every ``vehicle_angular_velocity`` sample with thrust
and torque setpoints stamped with its ``timestamp_sample`` (and, while it streams, ``offboard_control_mode``), so
simulated time moves only as it answers; arming and OFFBOARD go over MAVLink."""

from __future__ import annotations

import asyncio
import math
import struct
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

import pytest

pytest.importorskip("zenoh", reason="the optional extra zenoh (eclipse-zenoh) is not installed")

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.link.mavlink import px4_custom_mode
from sim.autopilot.control import Mixer
from tests.e2e.harness import Client, Truth, set_mode_command, start_emulator
from tests.sim.emulator.zenoh.router import Router, Sample, free_endpoint

pytestmark = pytest.mark.e2e

OFFBOARD = px4_custom_mode("OFFBOARD")
COM_OF_LOSS_T = 1.0  # s, the emulated PX4's default
OUTPUTS = ("vehicle_angular_velocity", "vehicle_odometry", "vehicle_control_mode", "vehicle_status",
           "vehicle_torque_setpoint")  # the last: PX4 publishes uORB instance 0 back, the client's own input
INPUTS = ("offboard_control_mode", "vehicle_thrust_setpoint", "vehicle_torque_setpoint", "actuator_motors")


@dataclass
class Answerer:
    """The lockstep client: answers each sample of the clock (``vehicle_angular_velocity`` over Zenoh, or ATTITUDE
    over MAVLink) with the current thrust and torque stamped with its time [µs]."""

    router: Router
    clock: str
    thrust_z: float = 0.0  # normalised, negative up
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stream_mode: bool = True
    last_mode_t: float = math.nan  # vehicle time [s] of the sample the last offboard_control_mode answered
    stamps: list[int] = field(default_factory=list)
    rates: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)

    answered: int = -1  # µs, the last stamp answered

    def __call__(self, s: Sample) -> None:
        if s.name != "vehicle_angular_velocity":
            return
        stamp = int(s.values["timestamp_sample"])
        self.stamps.append(stamp)
        self.rates.append((stamp * 1e-6, tuple(s.values["xyz"])))
        if self.clock == "angular_velocity":
            self.answer(stamp)

    def on_mavlink(self, msg) -> None:
        if self.clock == "attitude" and msg.get_type() == "ATTITUDE":
            self.answer(int(msg.time_boot_ms) * 1000)

    def answer(self, stamp: int) -> None:
        self.answered = stamp
        if self.stream_mode:
            self.router.publish("offboard_control_mode", {"timestamp": stamp, "thrust_and_torque": True})
            self.last_mode_t = stamp * 1e-6
        self.router.publish("vehicle_thrust_setpoint", {"timestamp": stamp, "timestamp_sample": stamp,
                                                        "xyz": (0.0, 0.0, self.thrust_z)})
        self.router.publish("vehicle_torque_setpoint", {"timestamp": stamp, "timestamp_sample": stamp,
                                                        "xyz": self.torque})

    def t(self) -> float:
        """Vehicle time [s] of the last sample answered."""
        return self.answered * 1e-6


@pytest.fixture
async def zenoh_vehicle(request: pytest.FixtureRequest) -> AsyncIterator[tuple[Router, object, Truth, Client]]:
    endpoint = free_endpoint()
    router = Router.open(endpoint)
    clock, *extra = getattr(request, "param", ("angular_velocity",))
    try:
        async with start_emulator("--autopilot", "px4", "--px4-version", "main", "--zenoh", endpoint, "--lockstep",
                                  "--zenoh-lockstep-clock", clock, "--speedup", "max", *extra) as emu:
            assert emu.ready["zenoh"] == endpoint and emu.ready["zenoh_node"].startswith("px4_")
            assert emu.ready["zenoh_lockstep_clock"] == clock
            truth = await Truth.open(emu.truth_url)
            api = await Client.open(emu.api_url)
            api.send(api.mav.heartbeat_encode(18, 8, 0, 0, 0))  # the API link is udpin: say hello for ATTITUDE
            ans = Answerer(router, clock)
            router.on_sample = ans
            api.on_message = ans.on_mavlink
            try:
                yield router, ans, truth, api
            finally:
                api.close()
                truth.close()
    finally:
        router.close()


async def _fly_to_offboard(router: Router, ans: Answerer, api: Client) -> Answerer:
    """Tokens seen, answering from the first sample on; OFFBOARD and armed on the ground."""
    await router.until(lambda: set(router.px4_topics("MP")) == set(OUTPUTS)
                       and set(router.px4_topics("MS")) == set(INPUTS)
                       and any(getattr(t, "is_px4", False) for t in router.tokens.values()))
    await router.until(lambda: ans.t() >= 0.6)  # > 2 Hz of offboard_control_mode for 0.4 s
    assert await api.command(*set_mode_command("OFFBOARD")) == 0
    assert await api.command(400, 1.0) == 0
    return ans


@pytest.mark.parametrize("zenoh_vehicle", [("angular_velocity",), ("attitude",)], indirect=True)
async def test_tokens_rates_lift_roll_and_offboard_loss(zenoh_vehicle) -> None:
    router, ans, truth, api = zenoh_vehicle
    await _fly_to_offboard(router, ans, api)

    # climb: thrust 0.7 of full (hover is 0.49 for the 1 kg quad_x) for 1 s of vehicle time
    z0 = (await truth.wait(lambda s: s["t"] >= ans.t() and s["armed"] > 0.5))["z"]
    t0 = ans.t()
    ans.thrust_z = -0.7
    await router.until(lambda: ans.t() >= t0 + 1.0)
    s = await truth.wait(lambda s: s["t"] >= t0 + 1.0)
    assert s["custom_mode"] == OFFBOARD and s["z"] < z0 - 0.5  # lifted (NED: up is -z)
    # vehicle_angular_velocity every 4 ms of vehicle time (250 Hz), in lockstep every one answered; counted over the
    # climb's second (how much of the boot the router saw before its subscription matched depends on the load: 285
    # samples in all in one make test, against more than 400 on a quiet machine)
    d = [b - a for a, b in zip(ans.stamps, ans.stamps[1:], strict=False)]
    assert set(d) == {4000}, [(ans.stamps[i], d[i - 2:i + 3]) for i in range(len(d)) if d[i] != 4000]
    assert sum(1 for x in ans.stamps if x >= t0 * 1e6) > 240
    odo = router.samples["vehicle_odometry"]
    assert odo[-1].values["pose_frame"] == 1 and odo[-1].size == 140
    span = (odo[-1].values["timestamp"] - odo[0].values["timestamp"]) * 1e-6
    assert (len(odo) - 1) / span == pytest.approx(125.0, rel=0.02)
    seqs = [s.sequence for s in router.samples["vehicle_angular_velocity"]]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # one publisher's sequence, nothing lost
    mode = router.samples["vehicle_control_mode"][-1].values
    assert (mode["flag_control_offboard_enabled"], mode["flag_control_attitude_enabled"],
            mode["flag_control_rates_enabled"], mode["flag_control_allocation_enabled"]) == (True, False, False, True)

    # roll: +0.02 normalised torque about x (body FRD) for 0.2 s: the body rolls right, p > 0
    ans.thrust_z, t1 = -0.5, ans.t()
    ans.torque = (0.02, 0.0, 0.0)
    await router.until(lambda: ans.t() >= t1 + 0.2)
    ans.torque = (0.0, 0.0, 0.0)
    s = await truth.wait(lambda s: s["t"] >= t1 + 0.2)
    roll = math.atan2(2 * (s["qw"] * s["qx"] + s["qy"] * s["qz"]), 1 - 2 * (s["qx"] ** 2 + s["qy"] ** 2))
    # what PX4's allocation makes of it on this airframe: 0.02 units of roll torque, the motors' first-order lag
    af = load_airframe(config_dir() / "vehicles" / "quad_x.toml")
    alpha = 0.02 * Mixer(af).unit_roll / af.inertia[0][0]  # rad/s^2
    p_lagged = alpha * (0.2 - af.motor_time_constant * (1.0 - math.exp(-0.2 / af.motor_time_constant)))
    assert 0.8 * p_lagged < s["p"] < 1.2 * p_lagged, (s["p"], p_lagged)
    assert roll > 0.5 * 0.5 * alpha * (0.2 - af.motor_time_constant) ** 2, math.degrees(roll)  # rolled right
    assert max(r[1][0] for r in ans.rates if r[0] > t1) > 0.5 * p_lagged  # the Zenoh rates saw it (estimate)
    assert abs(s["q"]) < 0.5 * s["p"] and abs(s["r"]) < 0.5 * s["p"]  # about x, not y or z

    # NaN refused: counted, and nothing of it reaches the vehicle (it flies on)
    stats0 = await truth.stats()
    router.publish("vehicle_torque_setpoint",
                   raw=b"\x00\x01\x00\x00" + struct.pack("<QQ3f", 1, 1, math.nan, 0.0, 0.0) + bytes(28))
    router.publish("vehicle_thrust_setpoint",
                   raw=b"\x00\x01\x00\x00" + struct.pack("<QQ3f", 1, 1, 0.0, 0.0, math.inf) + bytes(28))
    t2 = ans.t()
    await router.until(lambda: ans.t() >= t2 + 0.1)
    stats = await _stats_until(truth, stats0)
    assert stats["zenoh_in_refused"] == stats0["zenoh_in_refused"] + 2
    assert stats["nonfinite_motor_commands"] == 0 and stats["lockstep_timeouts"] == 0
    assert stats["lockstep_waits"] > 100  # a wait per sample, every one answered (no timeout)

    # offboard_control_mode stops: OFFBOARD lost COM_OF_LOSS_T after the last one, not before
    ans.stream_mode = False
    t_last = ans.last_mode_t
    await router.until(lambda: ans.t() >= t_last + COM_OF_LOSS_T + 0.2)
    s = await truth.wait(lambda s: s["t"] >= t_last + COM_OF_LOSS_T + 0.2)
    assert s["custom_mode"] != OFFBOARD
    # the last offboard_control_mode acts when it is taken: with the attitude clock, Zenoh input after an answer is
    # held to the next wait, one or more 4 ms samples later on a loaded machine (1.012 s seen in 1 of 5 runs)
    assert COM_OF_LOSS_T - 0.01 <= s["failsafe_time"] - t_last <= COM_OF_LOSS_T + 0.025, s["failsafe_time"] - t_last


async def _stats_until(truth: Truth, before: dict[str, float]) -> dict[str, float]:
    for _ in range(20):  # EMUSTATS come at 2 Hz of vehicle time: a few of them
        st = await truth.stats()
        if st["zenoh_in_refused"] >= before["zenoh_in_refused"] + 2:
            return st
    return st


# the emulator's default lockstep timeout (1 s of wall time): at 0.2 s one fresh-clone make test on a loaded machine
# timed out one wait whose answer came late (a timeout is a stall of the host, not of the link this test stalls)
@pytest.mark.parametrize("zenoh_vehicle", [("angular_velocity", "--fault", "zenoh:stall=2", "--lockstep-timeout",
                                             "1.0", "--speedup", "2")], indirect=True)
async def test_a_stalled_router_link_loses_offboard_and_the_outputs_go_on(zenoh_vehicle) -> None:
    router, ans, truth, api = zenoh_vehicle
    await _fly_to_offboard(router, ans, api)
    ans.thrust_z = -0.5
    assert ans.t() < 2.0
    # from 2 s on nothing arrives at the vehicle (a stalled sample still answers the lockstep wait, so simulated
    # time runs on as a vehicle's would): the signal is lost COM_OF_LOSS_T later
    s = await truth.wait(lambda s: s["t"] >= 2.0 + COM_OF_LOSS_T + 0.2)
    assert s["custom_mode"] != OFFBOARD
    assert 2.0 + COM_OF_LOSS_T - 0.01 <= s["failsafe_time"] <= 2.0 + COM_OF_LOSS_T + 0.01
    n = len(router.samples["vehicle_angular_velocity"])
    await router.until(lambda: len(router.samples["vehicle_angular_velocity"]) > n + 50)  # outputs go on
    st = await truth.stats()
    assert st["zenoh_in_stalled"] > 0 and st["lockstep_timeouts"] == 0


async def _stderr_until(emu, needle: str, timeout: float = 60.0) -> str:
    """The first stderr line of the emulator holding ``needle`` (looked at every 10 ms of wall time)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        line = next((ln for ln in emu.stderr if needle in ln), None)
        if line is not None:
            return line
        await asyncio.sleep(0.01)
    raise TimeoutError(f"no emulator line with {needle!r}: {''.join(emu.stderr)[-1500:]}")


@pytest.mark.wall_time("the app's router comes up and goes at moments of wall time: the subject is the retry and "
                       "the lost session, which no lockstep client drives")
async def test_the_session_is_tried_every_5_s_of_vehicle_time_and_never_reopened() -> None:
    endpoint = free_endpoint()
    async with start_emulator("--autopilot", "px4", "--px4-version", "main", "--zenoh", endpoint,
                              "--speedup", "4") as emu:
        truth = await Truth.open(emu.truth_url)
        try:
            await _stderr_until(emu, "unable to open session")  # the first try, at vehicle time 0: no router yet
            router = Router.open(endpoint)
            try:
                await router.until(lambda: len(router.samples.get("vehicle_angular_velocity", ())) > 10)
                first = router.samples["vehicle_angular_velocity"][0].values["timestamp"] * 1e-6
                # the second try, 5 s of vehicle time after the first (the open itself takes wall time, and
                # vehicle time runs on meanwhile; the third try would be at 10 s)
                assert 5.0 <= first < 7.0, first
                assert sum("unable to open session" in ln for ln in emu.stderr) == 1
                opened = await _stderr_until(emu, "open to")
                tried = float(opened.split("tried at t = ")[1].split(" s")[0])
                assert 5.0 < tried <= 5.0 + 2 * 0.001, opened  # 5 s of vehicle time after the first (t = 0.001)
            finally:
                router.close()
            gone = await _stderr_until(emu, "is gone")
            t_gone = float(gone.split("t = ")[1].split(" s")[0])
            again = Router.open(endpoint)  # a router again on the same endpoint: PX4 does not come back
            try:
                await truth.until_time(t_gone + 6.0)  # more than one retry period of vehicle time
                assert not again.samples and not again.px4_topics("MP")
            finally:
                again.close()
            st = await truth.stats()
            assert st["zenoh_session_attempts"] == 2 and st["zenoh_publish_failed"] > 250 * 5
            assert sum("is gone" in ln for ln in emu.stderr) == 1  # said once
        finally:
            truth.close()
