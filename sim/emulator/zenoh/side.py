"""PX4's Zenoh side: the emulated PX4 main's ``zenoh`` module (zenoh-pico, a client) over the same vehicle as
the MAVLink side, a :class:`~sim.emulator.core.LinkSide` beside it.

* Session: a Zenoh client of the app's router at the endpoint (``--zenoh tcp/127.0.0.1:7447``), tried at vehicle
  time 0 and every 5 s of vehicle time until a router answers (as PX4 does: "Unable to open session, make sure
  zenohd is running"). Once open it is never reopened: when the router is gone (its transport closes; also
  looked at every 0.5 s of vehicle time) every publish fails from then on, said once on stderr, counted
  (``zenoh_publish_failed``); PX4 must be restarted for a new session.
* Tokens: PX4's node token and one ``MP`` token per output, one ``MS`` per input, at the type hashes of PX4 main
  02e73e3b (:mod:`sim.emulator.zenoh.messages`).
* Outputs (after the boot's telemetry stage): ``vehicle_angular_velocity`` 250 Hz, ``vehicle_odometry`` 125 Hz
  (both from the emulator's estimate), ``vehicle_control_mode`` and ``vehicle_status`` 2 Hz and at once on a
  change of mode or arming; PX4's payload size (4 + o_size + 24, zero padding here) and 33-byte attachment
  (sequence per publisher from 1, vehicle time [µs], PX4's gid); ``CongestionControl.BLOCK``.
* Inputs (uORB instance 0): ``offboard_control_mode``, ``vehicle_thrust_setpoint``, ``vehicle_torque_setpoint``,
  ``actuator_motors`` (:meth:`sim.autopilot.px4.PX4.offboard_control_mode` and the two after it). ``timestamp``
  is overwritten with the vehicle's time, ``timestamp_sample`` passes through. Zenoh calls back on its own
  threads: a sample is queued and handled on the event loop (before each step, :meth:`drain`). One that does
  not decode, or holds a NaN/Inf, is refused and counted (``zenoh_in_refused``): none reaches the autopilot.
* Lockstep (``--lockstep`` with ``--zenoh``): each sample of lockstep's clock stops simulated time until a
  ``vehicle_torque_setpoint`` (or ``actuator_motors``) whose ``timestamp_sample`` [µs] is that sample's time
  arrives (:class:`~sim.scheduler.Scheduler`). The clock (``--zenoh-lockstep-clock``) is the API link's ATTITUDE
  (default: the app's control cycle runs on it; a MAVLink answer still counts) or this side's
  ``vehicle_angular_velocity`` (a pure Zenoh client). PX4's allocator runs on the torque setpoint and reads the
  latest thrust, so a client publishes the thrust first; a thrust stamped alike acts at the same simulated time.
  What the client sends after an answer, on either transport, acts at the next wait; a message racing an answer
  on the other transport acts when it arrives (two transports: their order is the network's).
* Fault: ``--fault zenoh:stall=S``: from S s of vehicle time on, inputs no longer arrive (counted
  ``zenoh_in_stalled``; in lockstep a stalled torque setpoint still answers the wait, so simulated time runs on as
  a vehicle's would): the router's forwarding to PX4 stopping for good, as measured with
  ``CongestionControl.DROP``; outputs go on.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import sys
from collections import deque
from dataclasses import dataclass
from typing import Any

from offboard.zenoh.cdr import CdrError, decode
from offboard.zenoh.keys import data_key
from sim.autopilot.core import Severity
from sim.emulator.core import Vehicle
from sim.emulator.runner import Runner
from sim.emulator.zenoh.messages import (
    ECHOES,
    INPUTS,
    ON_CHANGE,
    OUTPUTS,
    encode_sample,
    layout_of,
    node_token,
    output_values,
    topic_token,
)

__all__ = ["RETRY_S", "ZenohCounters", "ZenohSide"]

RETRY_S = 5.0  # s of vehicle time between two session attempts (PX4's zenoh module)
_LOSS_CHECK_S = 0.5  # s of vehicle time between two looks at the router
_ANSWERS = ("vehicle_torque_setpoint", "actuator_motors")  # what PX4's allocator runs on (and direct motors)


@dataclass
class ZenohCounters:
    """The Zenoh side's counters (in the emulator's stats and EMUSTATS)."""

    zenoh_out: int = 0  # samples published
    zenoh_in: int = 0  # samples received
    zenoh_in_refused: int = 0  # received and refused (no decode, NaN/Inf, refused by the autopilot)
    zenoh_in_stalled: int = 0  # received while the stall fault holds: dropped
    zenoh_publish_failed: int = 0  # samples due while the session was lost
    zenoh_session_attempts: int = 0  # session openings tried


@dataclass
class _Stream:
    interval: float
    next_t: float
    sequence: int = 0


class ZenohSide:
    """PX4's Zenoh bridge over ``vehicle`` (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        A PX4 (``--px4-version main``).
    runner : Runner
        The run loop (lockstep waits and held input).
    endpoint : str
        The app's router, ``tcp/<host>:<port>``.
    stall_at : float, optional
        Vehicle time [s] from which inputs no longer arrive (the stall fault).
    lockstep : bool
        Lockstep: the torque setpoints answer the waits.
    clock : {"attitude", "angular_velocity"}
        The samples waited on: the MAVLink API link's ATTITUDE (stamp ``time_boot_ms``, answered by a
        ``timestamp_sample`` of that many ms in µs) or this side's ``vehicle_angular_velocity`` (stamp µs).
    """

    def __init__(self, vehicle: Vehicle, runner: Runner, endpoint: str, stall_at: float | None = None,
                 lockstep: bool = False, clock: str = "attitude") -> None:
        self.vehicle = vehicle
        self.runner = runner
        self.scheduler = runner.scheduler
        self.endpoint = endpoint
        self.stall_at = stall_at
        self.lockstep = lockstep
        self.clock = clock
        self.counters = ZenohCounters()
        self.layouts = {t.name: layout_of(t.type_name) for t in (*OUTPUTS, *INPUTS)}  # LookupError: no such layout
        t0 = vehicle.ap.boot.telemetry
        self.streams = {o.name: _Stream(1.0 / o.rate, t0) for o in OUTPUTS}
        self.session: Any = None
        self.zid: str | None = None
        self.lost = False
        self._opening = False
        self._attempt_t = 0.0  # vehicle time [s] of the last session attempt
        self._next_attempt = 0.0
        self._next_loss_check = math.inf
        self._loop: asyncio.AbstractEventLoop | None = None
        self._publishers: dict[str, Any] = {}
        self._keep: list[Any] = []  # tokens and subscribers: alive while the session is
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._echo_seq: dict[str, int] = {}
        self._held = False
        self._last_state: tuple[bool, str] | None = None
        self._prev_rates: tuple[float, float, float] | None = None
        self._prev_rates_t = 0.0
        self.last_inputs: dict[str, dict[str, Any]] = {}  # the last accepted sample of each input, as PX4 holds it

    # ------------------------------------------------------------------ setup
    async def start(self, info: dict[str, Any]) -> None:
        """Bind to the running loop (the session is tried from vehicle time 0 on); adds ``zenoh`` to ``info``."""
        import zenoh  # noqa: F401  (the optional extra: fail here, before the ready line, if it is missing)

        self._loop = asyncio.get_running_loop()
        info["zenoh"] = self.endpoint
        info["zenoh_node"] = node_token("0").name

    def close(self) -> None:
        session, self.session = self.session, None
        if session is not None:
            try:
                session.close()
            except Exception as exc:  # closing a session whose router is gone
                print(f"emulator: zenoh: closing the session: {exc}", file=sys.stderr)

    def _attempt(self) -> None:
        """Try to open the session, on a thread (zenoh.open blocks); the result is taken on the loop."""
        loop = self._loop
        if loop is None or self._opening or self.session is not None or self.lost:
            return
        self._opening = True
        self._attempt_t = self.vehicle.t
        self.counters.zenoh_session_attempts += 1
        fut = loop.run_in_executor(None, self._open_blocking)
        fut.add_done_callback(self._opened)

    def _open_blocking(self) -> Any:
        import zenoh

        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        return zenoh.open(cfg)

    def _opened(self, fut: asyncio.Future) -> None:
        self._opening = False
        if fut.cancelled():  # the loop is shutting down
            return
        exc = fut.exception()
        if exc is not None:
            print(f"emulator: zenoh: unable to open session to {self.endpoint} (tried at t = {self._attempt_t:.3f} s), "
                  f"make sure the router is running (next try in {RETRY_S:g} s of vehicle time): {exc}",
                  file=sys.stderr)
            self.vehicle.recompute_next()
            return
        session = fut.result()
        try:
            self._declare(session)
        except Exception as exc:  # a session that closed meanwhile: lost, as PX4's would be
            print(f"emulator: zenoh: declaring on the new session failed: {exc!r}", file=sys.stderr)
            self._lose()
            return
        print(f"emulator: zenoh: session {self.zid} open to {self.endpoint} (tried at t = {self._attempt_t:.3f} s)",
              file=sys.stderr, flush=True)
        self._next_loss_check = self.vehicle.t + _LOSS_CHECK_S
        self.vehicle.recompute_next()

    def _declare(self, session: Any) -> None:
        import zenoh

        zid = str(session.zid())
        lv = session.liveliness()
        keep = [lv.declare_token(node_token(zid).key)]
        pubs = {}
        for out in OUTPUTS:
            tok = topic_token(zid, out, publishes=True)
            keep.append(lv.declare_token(tok.key))
            pubs[out.name] = session.declare_publisher(tok.data_key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                       express=True)
        for echo in ECHOES:
            tok = topic_token(zid, echo, publishes=True)
            keep.append(lv.declare_token(tok.key))
            pubs[f"echo:{echo.name}"] = session.declare_publisher(
                tok.data_key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        for inp in INPUTS:
            tok = topic_token(zid, inp, publishes=False)
            keep.append(lv.declare_token(tok.key))
            key = data_key(tok.domain, tok.topic, tok.type_name, tok.type_hash)
            keep.append(session.declare_subscriber(key, lambda s, n=inp.name: self._received(n, s)))
        # the router's transport closing: lost at once (zenoh's client would reconnect by itself; PX4's does not)
        keep.append(session.info.declare_transport_events_listener(self._transport_event, history=False))
        self.session, self.zid, self._publishers, self._keep = session, zid, pubs, keep

    def _transport_event(self, event: Any) -> None:
        """On a Zenoh thread: a transport opened or closed; a closed one loses the session (on the loop)."""
        import zenoh

        loop = self._loop
        if event.kind == zenoh.SampleKind.DELETE and loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._lose)

    def _lose(self) -> None:
        if self.lost or self.session is None:
            return
        self.lost = True
        print(f"emulator: zenoh: the router at {self.endpoint} is gone (t = {self.vehicle.t:.3f} s); PX4's zenoh "
              "module does not reconnect: every publish fails from now on (restart the emulator for a new session)",
              file=sys.stderr, flush=True)
        self._publishers = {}
        self._keep = []
        self.close()

    # ------------------------------------------------------------------ the vehicle's link side
    def emit_due(self, t: float) -> None:
        """Session attempts and loss checks, and every output due at ``t`` [s]."""
        if self.session is None and not self.lost and not self._opening and t >= self._next_attempt:
            self._next_attempt = t + RETRY_S
            self._attempt()
        if self.session is not None and t >= self._next_loss_check:
            self._next_loss_check = t + _LOSS_CHECK_S
            if not list(self.session.info.routers_zid()):
                self._lose()
        ap = self.vehicle.ap
        state = (ap.armed, ap.mode)
        changed = self._last_state is not None and state != self._last_state
        self._last_state = state
        half = 0.5 * self.vehicle.dt  # a slot is taken at the physics step nearest to it (t sums float steps)
        for name, st in self.streams.items():
            due = st.next_t <= t + half
            if due:
                st.next_t += st.interval
                if st.next_t <= t + half:  # behind (simulated time jumped): from now on
                    st.next_t = t + st.interval
            if due or (changed and name in ON_CHANGE and t >= ap.boot.telemetry):
                self._publish(name, st, t)

    def next_due(self) -> float:
        nxt = min(st.next_t for st in self.streams.values()) - 0.5 * self.vehicle.dt
        if self.session is None and not self.lost and not self._opening and self._next_attempt < nxt:
            nxt = self._next_attempt
        return min(nxt, self._next_loss_check) if self.session is not None else nxt

    def _rates_derivative(self, t: float, rates: tuple[float, float, float]) -> tuple[float, float, float]:
        prev, dt = self._prev_rates, t - self._prev_rates_t
        self._prev_rates, self._prev_rates_t = rates, t
        if prev is None or dt <= 0.0:
            return (0.0, 0.0, 0.0)
        return ((rates[0] - prev[0]) / dt, (rates[1] - prev[1]) / dt, (rates[2] - prev[2]) / dt)

    def _publish(self, name: str, st: _Stream, t: float) -> None:
        if self.session is None:
            if self.lost:
                self.counters.zenoh_publish_failed += 1
            return
        v = self.vehicle
        t_us = round(t * 1e6)  # t sums float steps: int() would give 3999 µs gaps
        est = v.est_reported
        deriv = self._rates_derivative(t, est.rates) if name == "vehicle_angular_velocity" else (0.0, 0.0, 0.0)
        values = output_values(name, self.layouts[name], t_us, v.ap, est, deriv)
        st.sequence += 1
        try:
            payload, attachment = encode_sample(self.layouts[name], values, st.sequence, t_us)
        except CdrError as exc:  # a non-finite estimate: never sent (counted, said)
            self.counters.zenoh_publish_failed += 1
            print(f"emulator: zenoh: {name} not sent at t = {t:.3f} s: {exc}", file=sys.stderr)
            return
        self._publishers[name].put(payload, attachment=attachment)
        self.counters.zenoh_out += 1
        if name == "vehicle_angular_velocity" and self.lockstep and self.clock == "angular_velocity":
            self.scheduler.attitude_delivered(t_us, t)

    # ------------------------------------------------------------------ inputs
    def _received(self, name: str, sample: Any) -> None:
        """On a Zenoh thread: queue the sample for the loop, and wake the loop for it.

        In lockstep only an answer (:data:`_ANSWERS`) wakes the loop: simulated time is stopped until one comes,
        so what arrives before it (the cycle's thrust, its offboard_control_mode) is handled in the same drain, in
        arrival order and at the same simulated time as if each had woken the loop itself; and what comes after
        an answer is held to the next wait anyway. Each wake of a sleeping loop costs about 100 µs of CPU here
        (docs/cpu.md): two a control cycle before this (thrust, torque), and the offboard_control_mode's.
        Outside lockstep every sample wakes the loop."""
        self._inbox.append((name, sample.payload.to_bytes()))
        if self.lockstep and name not in _ANSWERS:
            return  # handled before the next step (Runner drains every side) or with the answer that follows
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile (shutting down)
                loop.call_soon_threadsafe(self.drain)

    def hold(self) -> None:
        """Keep what arrives from now on until :meth:`release` (lockstep: the next wait)."""
        self._held = True

    def release(self) -> None:
        self._held = False
        self.drain()

    def drain(self) -> None:
        """Handle every queued sample (on the loop, before stepping), unless held."""
        while self._inbox and not self._held:
            name, payload = self._inbox.popleft()
            self.handle(name, payload)

    def handle(self, name: str, payload: bytes) -> None:
        """One received sample of input ``name`` (raw payload), at the current vehicle time."""
        v = self.vehicle
        self.counters.zenoh_in += 1
        stalled = self.stall_at is not None and v.t >= self.stall_at
        if stalled:
            self.counters.zenoh_in_stalled += 1
            if not self.lockstep:
                return
        try:
            # actuator_motors: PX4 leaves the unused channels NaN; the four motors are checked by the autopilot
            values = decode(self.layouts[name], payload, allow_nonfinite=("control",) if name == "actuator_motors"
                            else False)
        except CdrError as exc:  # wrong size, NaN/Inf (NonFiniteError is a CdrError): refused
            if stalled:
                return
            self.counters.zenoh_in_refused += 1
            v.ap.say(Severity.WARNING, f"zenoh {name} refused: {exc}"[:50])
            return
        values["timestamp"] = round(v.t * 1e6)  # PX4 stamps what it receives with its own time
        t_apply = v.t
        sched = self.scheduler
        stamped = self.lockstep and name in ("vehicle_thrust_setpoint", *_ANSWERS)
        stamp = self._stamp(int(values["timestamp_sample"])) if stamped else None
        if stamp is not None and name == "vehicle_thrust_setpoint":  # read with the torque that answers: same time
            ts = sched.sent_time(stamp, v.t)
            if ts is not None:
                t_apply = ts
        elif stamp is not None and name in _ANSWERS:
            was_blocked = sched.blocked
            ts = sched.answer(stamp, v.t, self.runner.wall_time(), exact=True)
            if ts is not None:
                t_apply = ts
                if was_blocked and not sched.blocked:
                    self.runner.hold_input(self)  # what comes after the answer acts at the next wait
                    self.runner.wake()
        if stalled:
            return  # lockstep is the simulation's clock, not the vehicle's link: a stalled input still answers it
        if t_apply <= v.t:
            self._apply(name, values)
        else:
            v.schedule(t_apply, lambda n=name, vals=values: self._apply(n, vals))

    def _stamp(self, timestamp_sample_us: int) -> int | None:
        """The lockstep stamp a ``timestamp_sample`` [µs] answers: itself (angular-velocity clock), or the
        ATTITUDE's time_boot_ms it is within 1 µs of (a client that truncates ms * 1e-3 * 1e6 sends 1 µs less)."""
        if self.clock == "angular_velocity":
            return timestamp_sample_us
        tb = (timestamp_sample_us + 1) // 1000
        return tb if abs(timestamp_sample_us - tb * 1000) <= 1 else None

    def _apply(self, name: str, values: dict[str, Any]) -> None:
        ap = self.vehicle.ap
        now = self.vehicle.t
        if name == "offboard_control_mode":
            flags = frozenset(k for k, val in values.items() if k != "timestamp" and val is True)
            why = ap.offboard_control_mode(flags, now)  # type: ignore[attr-defined]
        elif name == "vehicle_torque_setpoint":
            why = ap.thrust_torque_setpoint(tuple(values["xyz"]), None, now)  # type: ignore[attr-defined]
        elif name == "vehicle_thrust_setpoint":
            why = ap.thrust_torque_setpoint(None, tuple(values["xyz"]), now)  # type: ignore[attr-defined]
        else:
            why = ap.actuator_motors(list(values["control"]), now)  # type: ignore[attr-defined]
        if why:
            self.counters.zenoh_in_refused += 1
        else:
            self.last_inputs[name] = values
            self._echo(name, values)
        self.vehicle.recompute_next()

    def _echo(self, name: str, values: dict[str, Any]) -> None:
        """PX4 publishes the uORB topic an input was written to (:data:`ECHOES`), as it was taken."""
        pub = self._publishers.get(f"echo:{name}")
        if pub is None:
            return
        self._echo_seq[name] = seq = self._echo_seq.get(name, 0) + 1
        try:
            payload, attachment = encode_sample(self.layouts[name], values, seq, round(self.vehicle.t * 1e6))
        except CdrError:
            return
        pub.put(payload, attachment=attachment)
        self.counters.zenoh_out += 1
