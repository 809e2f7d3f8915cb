"""``python -m sim --lockstep``: simulated time waits for the client's setpoint stamped with each ATTITUDE's time
(docs/lockstep.md). The real emulator as a subprocess, a small pymavlink client answering every ATTITUDE; the
assertions are on simulated time and counters, never on wall-clock timings.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import struct
import sys
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

import pytest

from offboard.link.mavlink import MavlinkConnection, open_mavlink
from sim.emulator.bench import ROOT
from sim.emulator.cli import config_from_args
from sim.emulator.mavlink.protocol import setpoint_stamp
from sim.scheduler import _RECENT, DEFAULT_CLIENT_DELAY, Scheduler

WALL = 60.0  # s, generous bound on every wait of the test (a loaded 2-core machine)
ATT_HZ = 250.0  # ATTITUDE rate on the API link, as the app asks
I_LAST_SP, I_T = 16, 21  # TRUTH data indices: last_setpoint_time, sim time


@dataclass
class Run:
    ready: dict[str, Any]
    stderr: list[str] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)


@dataclass
class Answerer:
    """Answers every ATTITUDE with SET_ATTITUDE_TARGET stamped with its time_boot_ms (zero rates, thrust 0.5).

    With ``fly``, on the first ATTITUDE at or after 0.6 s it also asks for OFFBOARD and arms, then answers with
    thrust 0.6 (a climb): commands sent *before* the answer reach the emulator while it waits, so they too act at a
    fixed simulated time."""

    answering: Callable[[int], bool] = lambda tb: True
    fly: bool = False
    conn: MavlinkConnection | None = None
    received: list[int] = field(default_factory=list)  # time_boot_ms of every ATTITUDE [ms]
    answered: int = 0
    commanded: bool = False
    spoke: bool = False

    def on_message(self, msg: Any, peer: Any) -> None:
        if self.conn is not None and not self.spoke:
            # say hello on the first message, as the app's heartbeat does: a --lockstep-at-boot emulator holds
            # simulated time until its client speaks (at most 30 s of wall time, then it free-runs)
            self.spoke = True
            self.conn.send(self.conn.mav.heartbeat_encode(18, 8, 0, 0, 4))
        if msg.get_type() != "ATTITUDE" or self.conn is None:
            return
        tb = int(msg.time_boot_ms)
        self.received.append(tb)
        if not self.answering(tb):
            return
        m = self.conn.mav
        if self.fly and tb >= 600 and not self.commanded:
            self.commanded = True
            self.conn.send(m.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0), peer)  # DO_SET_MODE OFFBOARD
            self.conn.send(m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), peer)  # arm
        self.answered += 1
        thrust = 0.6 if self.commanded else 0.5
        self.conn.send(m.set_attitude_target_encode(tb, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust),
                       peer)


@dataclass
class TruthLog:
    samples: list[Any] = field(default_factory=list)
    waiters: list[tuple[Callable[[Any], bool], asyncio.Future]] = field(default_factory=list)

    def on_message(self, msg: Any, peer: Any) -> None:
        if msg.get_type() != "DEBUG_FLOAT_ARRAY" or msg.array_id != 2:
            return
        self.samples.append(msg)
        for pred, fut in list(self.waiters):
            if not fut.done() and pred(msg):
                fut.set_result(msg)

    async def wait(self, pred: Callable[[Any], bool]) -> Any:
        for m in self.samples:
            if pred(m):
                return m
        fut = asyncio.get_running_loop().create_future()
        self.waiters.append((pred, fut))
        return await asyncio.wait_for(fut, WALL)

    @property
    def t(self) -> float:
        return self.samples[-1].time_usec * 1e-6 if self.samples else 0.0


@contextlib.asynccontextmanager
async def emulator(client: Answerer, truth: TruthLog, *args: str) -> AsyncIterator[Run]:
    """``python -m sim ARGS`` with the API link sent to ``client`` and a truth link; stats parsed at exit."""
    api = await open_mavlink("udpin://127.0.0.1:0", 245, 190, client.on_message)
    client.conn = api
    cmd = [sys.executable, "-m", "sim", "--api", f"udpout://127.0.0.1:{api.link.local_port}", "--gcs", "none",  # type: ignore[union-attr]
           "--truth", "tcpin://127.0.0.1:0", "--rate", f"api:ATTITUDE={ATT_HZ:g}", *args]
    proc = await asyncio.create_subprocess_exec(*cmd, cwd=str(ROOT), env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    run = Run({})
    tl: MavlinkConnection | None = None
    try:
        assert proc.stdout is not None and proc.stderr is not None
        while True:
            line = (await asyncio.wait_for(proc.stdout.readline(), WALL)).decode()
            assert line, f"emulator exited before it was ready: {(await proc.stderr.read()).decode()[-2000:]}"
            if line.startswith("EMULATOR READY "):
                run.ready = json.loads(line[len("EMULATOR READY "):])
                break
        # TCP: the emulator at --speedup max outruns this process, and a UDP truth link would lose samples
        tl = await open_mavlink(f"tcpout://127.0.0.1:{run.ready['truth_local_port']}", 250, 250, truth.on_message)
        tl.send(tl.mav.heartbeat_encode(6, 8, 0, 0, 0))
        yield run
        _, err = await asyncio.wait_for(proc.communicate(), WALL)  # --duration ends it
        run.stderr = err.decode().splitlines()
        stats = [x for x in run.stderr if x.startswith("emulator: stats ")]
        assert stats, "\n".join(run.stderr[-30:])
        run.stats = json.loads(stats[-1][len("emulator: stats "):])
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        api.close()
        if tl is not None:
            tl.close()


# ------------------------------------------------------------------------------------------------ (a) engages
async def test_lockstep_engages_and_each_setpoint_is_applied_one_client_delay_after_its_attitude():
    client, truth = Answerer(), TruthLog()
    async with emulator(client, truth, "--lockstep", "--speedup", "max", "--duration", "3") as run:
        assert run.ready["lockstep"] is True and run.ready["client_delay"] == DEFAULT_CLIENT_DELAY
    st = run.stats
    assert st["t"] >= 3.0
    assert st["lockstep_engagements"] == 1 and st["lockstep_timeouts"] == 0
    assert st["lockstep_waits"] >= ATT_HZ * 1.0  # engaged long before t = 2 s: one wait per ATTITUDE since
    assert st["lockstep_answers"] >= st["lockstep_waits"] - 1  # every wait but maybe the last ended by its answer
    # Once engaged, the newest setpoint is never older than one ATTITUDE period plus the client delay (rounded up
    # to the physics step, where the delay queue is served) - in free-run at max speed it would be tens of ms.
    dt = 1e-3
    late = [m for m in truth.samples if m.data[I_T] > 2.0]
    assert len(late) >= 40
    for m in late:
        age = m.data[I_T] - m.data[I_LAST_SP]
        assert -1e-5 <= age <= 1.0 / ATT_HZ + math.ceil(DEFAULT_CLIENT_DELAY / dt) * dt + 1e-5, age


# ------------------------------------------------------------------------------------------------ (b) waits, times out
async def test_simulated_time_stops_while_the_client_is_silent_then_times_out_and_free_runs():
    hold: dict[str, float] = {}
    silent = asyncio.Event()

    def answering(tb: int) -> bool:
        if tb < 1000 or "resume" in hold:
            return True
        if "t" not in hold:
            hold["t"] = tb * 1e-3  # the first ATTITUDE not answered [s]
            silent.set()
        return False

    client, truth = Answerer(answering), TruthLog()
    async with emulator(client, truth, "--lockstep", "--speedup", "max", "--duration", "6") as run:
        await asyncio.wait_for(silent.wait(), WALL)
        await asyncio.sleep(0.3)  # the client's silence (wall time) - not a synchronisation
        t_hold = hold["t"]
        bound = t_hold + 1.0 / ATT_HZ + DEFAULT_CLIENT_DELAY + 1e-5  # no step past the unanswered ATTITUDE
        assert max(m.data[I_T] for m in truth.samples) <= bound
        assert max(client.received) * 1e-3 <= bound and client.received[-1] * 1e-3 == t_hold  # nothing newer came
        await truth.wait(lambda m: m.data[I_T] > t_hold + 0.3)  # after the 1 s wall timeout: free-running
        hold["resume"] = 1.0  # answer again: a stamped setpoint engages lockstep once more
    st = run.stats
    # the silence timed out (once; a loaded machine may add one more while the client catches up), and the client's
    # answers engaged lockstep again
    assert 1 <= st["lockstep_timeouts"] <= 2
    assert st["lockstep_engagements"] >= 2
    assert st["lockstep_wait_s"] >= 1.0  # the timed-out wait lasted the timeout (a counter, not a timing bound)


# ------------------------------------------------------------------------------------------------ (c) bit for bit
async def _truth_bytes(*args: str) -> list[bytes]:
    client, truth = Answerer(fly=True), TruthLog()
    async with emulator(client, truth, "--lockstep-at-boot", "--speedup", "max", "--duration", "2.5", *args) as run:
        pass
    assert run.stats["lockstep_timeouts"] == 0 and run.stats["lockstep_engagements"] == 0  # engaged from boot
    span = [m for m in truth.samples if 0.5 <= m.time_usec * 1e-6 <= 2.0]
    last = span[-1].data
    assert last[13] == 1.0 and last[15] == float(6 << 16) and last[2] < -0.3  # armed, OFFBOARD, climbed > 0.3 m
    return [struct.pack("<Q58f", m.time_usec, *m.data) for m in span]  # the wire payload of each TRUTH sample


@pytest.mark.parametrize("extra", [(), ("--noise", "--fault", "api:latency=0.004,jitter=0.002,loss=0.02")],
                         ids=["plain", "noise+faults"])
async def test_same_seed_same_client_gives_the_same_truth_bit_for_bit(extra):
    args = ("--seed", "7", "--autopilot", "px4", *extra)
    a = await _truth_bytes(*args)
    b = await _truth_bytes(*args)
    assert len(a) >= 74  # 50 Hz over [0.5, 2.0] s of simulated time (UDP on loopback: none lost)
    assert a == b


# ------------------------------------------------------------------------------------------------ (d) off by default
async def test_without_lockstep_nothing_waits():
    client, truth = Answerer(), TruthLog()
    async with emulator(client, truth, "--speedup", "max", "--duration", "2") as run:
        assert run.ready["lockstep"] is False and "client_delay" not in run.ready
    st = run.stats
    assert st["t"] >= 2.0 and client.answered > 0
    assert st["lockstep_waits"] == st["lockstep_timeouts"] == st["lockstep_engagements"] == 0


# ------------------------------------------------------------------------------------------------ units
def test_options_and_validation():
    cfg = config_from_args([])
    assert not cfg.lockstep and cfg.lockstep_timeout == 1.0 and cfg.client_delay == 0.00023
    cfg = config_from_args(["--lockstep", "--lockstep-timeout", "0.5", "--client-delay", "0.001"])
    assert cfg.lockstep and cfg.lockstep_timeout == 0.5 and cfg.client_delay == 0.001
    assert config_from_args(["--lockstep-at-boot"]).lockstep
    for bad in (["--lockstep-timeout", "0"], ["--lockstep-timeout", "nan"], ["--client-delay", "-1"]):
        with pytest.raises(ValueError, match=bad[0]):
            config_from_args(bad)


def test_setpoint_stamps_match_what_the_app_sends():
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=190)
    for tb in (0, 1, 4007, 1025, 3_599_999):  # the app sends int(t * 1e3), int(t * 1e6) with t = tb * 1e-3
        t = tb * 1e-3
        att = mav.set_attitude_target_encode(int(t * 1e3), 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.5)
        act = mav.set_actuator_control_target_encode(int(t * 1e6), 0, 1, 1, [0.0] * 8)
        assert setpoint_stamp(att) in (tb, tb - 1)  # truncation: 0.4 % of the app's stamps are tb - 1
        assert setpoint_stamp(act) == tb
        s = Scheduler(math.inf, 0.004, lockstep=True, engaged=True)
        s.attitude_delivered(tb, t)
        assert s.blocked
        assert s.answer(setpoint_stamp(att), t, 0.0) == pytest.approx(t + DEFAULT_CLIENT_DELAY)  # type: ignore[arg-type]
        assert not s.blocked
    assert setpoint_stamp(mav.set_actuator_control_target_encode(1_000_500, 0, 1, 1, [0.0] * 8)) is None
    assert setpoint_stamp(mav.heartbeat_encode(6, 8, 0, 0, 0)) is None


def test_scheduler_timeout_disengages_and_a_stamped_setpoint_reengages():
    s = Scheduler(math.inf, 0.004, lockstep=True, timeout=1.0, engaged=True)
    s.attitude_delivered(200, 0.2)
    s.begin_wait(10.0)
    assert not s.check_timeout(0.2, 10.5) and s.blocked
    assert s.check_timeout(0.2, 11.0) and not s.blocked and not s.engaged
    s.attitude_delivered(204, 0.204)  # free-running: delivered, not waited for
    assert not s.blocked
    assert s.answer(200, 0.3, 11.1) == 0.3  # a late answer engages, applied now
    assert s.engaged and s.stats.lockstep_engagements == 1 and s.stats.lockstep_timeouts == 1
    s.attitude_delivered(300, 0.3)
    assert s.blocked
    assert s.answer(999, 0.3, 11.2) is None and s.blocked  # no such ATTITUDE: an ordinary message


def test_scheduler_release_disengages_at_once_and_a_stamped_setpoint_reengages():
    s = Scheduler(math.inf, 0.004, lockstep=True, timeout=3.0, engaged=True)
    s.attitude_delivered(200, 0.2)
    s.begin_wait(10.0)
    assert s.blocked
    s.release(0.2, 10.01)  # the client says it leaves: no timeout waited
    assert not s.blocked and not s.engaged
    assert s.stats.lockstep_releases == 1 and s.stats.lockstep_timeouts == 0
    assert s.stats.lockstep_wait_s == pytest.approx(0.01)
    s.attitude_delivered(204, 0.204)
    assert not s.blocked  # free-running
    assert s.answer(204, 0.21, 10.1) is not None and s.engaged  # a client that answers again engages it again


def test_an_answered_stamp_sent_again_is_not_waited_for_until_it_is_forgotten():
    # A client that drops a sample sends the stamp of the last one again: never answered, so never held. The
    # scheduler remembers the last _RECENT answered stamps (an ordered set), the oldest forgotten first.
    s = Scheduler(math.inf, 0.004, lockstep=True, engaged=True)
    s.attitude_delivered(100, 0.1)
    assert s.answer(100, 0.1, 0.0) is not None and not s.blocked
    s.attitude_delivered(100, 0.104)  # the answered stamp again: not held
    assert not s.blocked
    for tb in range(1000, 1000 + _RECENT):  # _RECENT stamps answered after it: 100 is the oldest, forgotten
        s.attitude_delivered(tb, tb * 1e-3)
        assert s.blocked
        assert s.answer(tb, tb * 1e-3, 0.0) is not None and not s.blocked
    s.attitude_delivered(1000 + _RECENT - 1, 9.0)  # the newest answered stamp again: still remembered
    assert not s.blocked
    s.attitude_delivered(100, 9.0)  # forgotten: a new stamp, held again
    assert s.blocked


def test_the_apps_release_command_is_the_emulators():
    from offboard.vehicle.mavlink_backend import LOCKSTEP_RELEASE_COMMAND
    from sim.emulator.defs import EMU_CMD_LOCKSTEP_RELEASE

    assert LOCKSTEP_RELEASE_COMMAND == EMU_CMD_LOCKSTEP_RELEASE == 31011  # MAV_CMD_USER_2


# ------------------------------------------------------------------------------------------------ (d) the client leaves
async def test_a_client_that_says_it_leaves_frees_simulated_time_without_a_timeout():
    left = asyncio.Event()

    def answering(tb: int) -> bool:
        if tb < 1000:
            return True
        if not left.is_set():
            assert client.conn is not None
            client.conn.send(client.conn.mav.command_long_encode(1, 1, 31011, 0, 0, 0, 0, 0, 0, 0, 0))
            left.set()
        return False

    client, truth = Answerer(answering), TruthLog()
    # a 60 s lockstep timeout: only the release can let simulated time reach the 4 s --duration
    async with emulator(client, truth, "--lockstep", "--speedup", "max", "--lockstep-timeout", "60",
                        "--duration", "4") as run:
        await asyncio.wait_for(left.wait(), WALL)
    st = run.stats
    assert st["t"] >= 4.0
    assert st["lockstep_releases"] == 1 and st["lockstep_timeouts"] == 0
