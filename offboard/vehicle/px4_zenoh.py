"""The app's side of PX4's Zenoh bridge for ``--output torque|motors``: PX4's graph, its inputs, its health.

PX4 ≥ 1.14 built with its ``zenoh`` module (a zenoh-pico client) bridges uORB topics, in the rmw_zenoh key layout,
to a Zenoh router. The app is that router (``--zenoh-mode router``, default, listening on ``--zenoh``), or a client
of one already running (``--zenoh-mode client``: a zenohd that outlives the flights — PX4 never reconnects once
its router has gone, so with the app as router PX4 must be restarted between flights). MAVLink stays the link for
the heartbeat, arming, modes, parameters, failsafes and the telemetry that drives the control cycle (ATTITUDE at
the loop rate: its staleness and silence rules, lockstep and the .tlog are the same on every output path); Zenoh
carries the setpoints, and PX4's ``vehicle_angular_velocity`` (uORB-direct, 250 Hz) is watched as the health of the
Zenoh path (docs/px4-zenoh.md).

What happens, in order (:meth:`Px4Zenoh.open`, before anything is armed):

1. the session opens and PX4's liveliness tokens are read (``@ros2_lv/**`` with history): PX4's node token, one
   ``MS`` token per topic it subscribes and one ``MP`` per topic it publishes, with the type and RIHS01 hash;
2. within ``--zenoh-timeout`` [s of vehicle time] PX4 must be seen, subscribe every input this output needs
   (``offboard_control_mode``, ``vehicle_thrust_setpoint`` + ``vehicle_torque_setpoint``, or ``actuator_motors``)
   and publish ``vehicle_angular_velocity``, each with a type hash whose layout this code knows
   (:mod:`offboard.zenoh.cdr`), and a first ``vehicle_angular_velocity`` sample must arrive; else a
   :class:`~offboard.vehicle.personality.VehicleError` (exit 2) names the PX4 command or setting that fixes it;
3. publishers are declared on PX4's own keys (from its tokens, never hard-coded) with
   ``CongestionControl.BLOCK`` (with DROP the router was measured to stop forwarding to PX4 for good) and
   ``express``.

Then every setpoint of the control cycle is the setpoint messages, stamped ``timestamp_sample`` = the vehicle time
of the ATTITUDE it answers (PX4 overwrites ``timestamp``), after an ``offboard_control_mode`` (thrust_and_torque or
direct_actuator) every :data:`OCM_PERIOD_S` of vehicle time. That stream is the cycle's own: it stops with the
cycle, so a stopped app loses OFFBOARD through PX4's COM_OF_LOSS_T failsafe (a timer of its own would keep PX4 in
OFFBOARD on a dead cycle). Nothing
non-finite is ever encoded (:func:`offboard.zenoh.cdr.encode` refuses it).

Health (:meth:`Px4Zenoh.fault`), each a failsafe of the supervisor: PX4's node token withdrawn (its session gone);
no ``vehicle_angular_velocity`` for the staleness limit of vehicle time (the flow from PX4 stopped); and on the torque
path, the round trip: PX4 publishes its uORB ``vehicle_torque_setpoint`` back, which in thrust_and_torque is the
app's own setpoint with its stamp, so once PX4 has echoed one, an echo older than the newest setpoint sent by the
limit means PX4 no longer takes them (the router stopped forwarding to PX4: what zenoh's DROP congestion control
was measured to do, silently, while PX4's outputs still flowed).

Threads: Zenoh calls back on its own threads; :mod:`offboard.zenoh.session` decodes there and posts each sample
and token to the event loop, where this module only stores the newest sample's time and the control mode.
"""

from __future__ import annotations

import collections
import os
import time
from collections.abc import Callable
from typing import Any

from offboard.output.adapters import Setpoint
from offboard.vehicle.personality import VehicleError
from offboard.zenoh import cdr
from offboard.zenoh.discovery import Px4ZenohGraph
from offboard.zenoh.keys import output_wildcard
from offboard.zenoh.session import (
    Px4Sample,
    ZenohPublisher,
    ZenohSession,
    ZenohSessionConfig,
    ZenohSessionError,
    ZenohUnavailableError,
)

__all__ = ["HEALTH_TOPIC", "INPUTS", "OCM_PERIOD_S", "ZENOH_STALE_S", "Px4Zenoh"]

INPUTS = {"torque": ("offboard_control_mode", "vehicle_thrust_setpoint", "vehicle_torque_setpoint"),
          "motors": ("offboard_control_mode", "actuator_motors")}
"""PX4 inputs (``/fmu/in/<name>``) each output path publishes."""
HEALTH_TOPIC = "vehicle_angular_velocity"
"""The PX4 output whose flow is the health of the Zenoh path (250 Hz, uORB-direct)."""
CONTROL_MODE_TOPIC = "vehicle_control_mode"
ECHO_TOPIC = "vehicle_torque_setpoint"
"""PX4 publishes its uORB ``vehicle_torque_setpoint`` (instance 0): in thrust_and_torque that is the app's own input,
``timestamp_sample`` passed through, so its flow back proves PX4 takes the app's setpoints (the round trip)."""
ZENOH_STALE_S = 0.25
"""Least staleness limit [s of vehicle time] of PX4's ``vehicle_angular_velocity`` over Zenoh. The flow reaches the
app through Zenoh's own threads, whose delivery on a loaded 2-core machine next to a real-time PX4 SITL was seen
52 ms behind the MAVLink ATTITUDE of the same instant (a 50 ms limit ended a healthy flight); PX4's own
COM_OF_LOSS_T (default 1 s) acts on the input side, so 0.25 s still fails safe well before PX4 would."""
OCM_PERIOD_S = 0.02
"""``offboard_control_mode`` goes with the first setpoint of every 20 ms of vehicle time (50 Hz; PX4 needs more than
2 Hz): one put instead of three per cycle at 250 Hz, the stream still tied to the control cycle."""


def _gid_of(node: str) -> bytes | None:
    """The 16-byte gid in PX4's attachments: the hex guid of its node name ``px4_<32 hex>``."""
    try:
        gid = bytes.fromhex(node.removeprefix("px4_"))
    except ValueError:
        return None
    return gid if len(gid) == 16 else None


ECHO_STILL_HEARD_S = 0.05
"""Vehicle time [s]: an echo of a recent setpoint heard this recently means the echoes still flow, only late (a queueing
link), rather than stopped (the router no longer forwarding); the failsafe is the same, the message says which."""

class Px4Zenoh:
    """One PX4 over Zenoh (see the module docstring).

    Parameters
    ----------
    kind : str
        The output path: ``"torque"`` or ``"motors"``.
    endpoint : str
        ``--zenoh``: where the router listens (router mode) or the router to connect to (client mode).
    mode : str
        ``"router"`` or ``"client"``.
    stale_after : float
        Staleness limit [s of vehicle time] of PX4's ``vehicle_angular_velocity``.
    silence_floor : float
        Least local time [s] without a ``vehicle_angular_velocity`` sample that may count as stale too (the app's
        ``--link-silence``; 0: none, the default). Against an emulator in lockstep on a shared machine the vehicle
        clock runs several times faster than local time while Zenoh's delivery threads may be descheduled: 0.25 s
        of vehicle time is then about 40 ms of local time (one such stall failed a healthy lockstep flight).
    """

    def __init__(self, kind: str, endpoint: str, mode: str, stale_after: float, silence_floor: float = 0.0) -> None:
        if kind not in INPUTS:
            raise ValueError(f"unknown Zenoh output {kind!r}")
        self.kind = kind
        self.config = ZenohSessionConfig(mode, endpoint)  # type: ignore[arg-type]
        self.stale_after = float(stale_after)
        self.silence_floor = float(silence_floor)
        self._rate_local: float | None = None  # local monotonic time [s] of the newest vehicle_angular_velocity
        self.graph = Px4ZenohGraph()
        self.session: ZenohSession | None = None
        self._pubs: dict[str, tuple[ZenohPublisher, cdr.Layout]] = {}
        self._templates: dict[str, dict[str, Any]] = {}
        self._node: str | None = None  # PX4's node name once found
        self._px4_gid: bytes | None = None  # the gid PX4 attaches to its samples (its node guid)
        self.ignored = 0  # samples on PX4's keys from any other node (or before PX4 was found)
        self._gid = os.urandom(16)
        self._ocm_t: float | None = None  # vehicle time [s] of the last offboard_control_mode sent
        self._sent_stamps: collections.deque[int] = collections.deque(maxlen=64)  # stamps [µs] of recent setpoints
        self._last_sent_t: float | None = None  # vehicle time [s] of the newest non-neutral setpoint sent
        self.last_echo_t: float | None = None  # the newest of them PX4 echoed on /fmu/out/vehicle_torque_setpoint
        self.echoes = 0
        self.echo_gap_max = 0.0  # largest step [s] between the stamps of consecutive echoes (PX4 echoing every one?)
        self.echo_age_max = 0.0  # largest age [s] of the newest echo behind the newest setpoint sent, in OFFBOARD
        self._echo_heard: float | None = None  # PX4 time [s] (its attachment) it last echoed one of the setpoints
        self.to_px4_max = 0.0  # largest PX4 time of an echo minus the stamp it echoes [s]: stamp to PX4 taking it
        self._seq = 0
        self.last_rate_t: float | None = None  # PX4 time [s] of the newest vehicle_angular_velocity sample
        self.rate_samples = 0
        self.control_mode: dict[str, Any] | None = None
        self.sent = 0
        self.refused = 0

    # ------------------------------------------------------------------ open
    async def start(self) -> None:
        """Open the session and subscribe (no wait): done first of all, so that a PX4 retrying its session every
        5 s finds the router as early as it can.

        Raises
        ------
        VehicleError
            The extra is not installed, or the endpoint cannot be opened.
        """
        try:
            self.session = session = await ZenohSession.open(self.config)
        except ZenohUnavailableError as exc:
            raise VehicleError(f"--output {self.kind}: {exc}") from None
        except ZenohSessionError as exc:
            raise VehicleError(f"--zenoh {self.config.endpoint} ({self.config.mode}): {exc}") from None
        session.watch_liveliness(self.graph.on_event)
        # Subscribed before PX4 joins (any type and hash: the layout comes from each sample's own key), so that the
        # router's interest is there when PX4's client declares its publishers; samples of any other node are
        # counted and ignored (:meth:`_from_px4`).
        session.subscribe(output_wildcard(HEALTH_TOPIC), self._on_rates)
        session.subscribe(output_wildcard(CONTROL_MODE_TOPIC), self._on_mode)
        if self.kind == "torque":
            session.subscribe(output_wildcard(ECHO_TOPIC), self._on_echo)

    async def open(self, wait_for: Callable[[Callable[[], bool], float], Any], say: Callable[[str], None],
                   timeout: float) -> None:
        """Read PX4's graph and declare the publishers (see the module docstring); :meth:`start` first if it was
        not.

        Parameters
        ----------
        wait_for : callable
            The vehicle-time wait of the backend (``waits.wait_for(predicate, timeout)``).
        say : callable
            Where messages go.
        timeout : float
            How long [s of vehicle time] PX4 has to show its session, its topics and a first sample.

        Raises
        ------
        VehicleError
            The extra is not installed, the endpoint cannot be opened, or PX4's graph lacks something (each named,
            with the fix).
        """
        if self.session is None:
            await self.start()
        session = self.session
        assert session is not None
        graph, need = self.graph, INPUTS[self.kind]
        ep = self.config.endpoint
        say(f"zenoh: {'listening on' if self.config.mode == 'router' else 'connected to'} {ep}; waiting up to "
            f"{timeout:g} s for PX4's session")
        await wait_for(lambda: not graph.check(need, (HEALTH_TOPIC,), endpoint=ep), timeout)
        missing = graph.check(need, (HEALTH_TOPIC,), endpoint=ep)
        if missing:
            raise VehicleError("; ".join(str(m) for m in missing))
        px4 = graph.px4
        assert px4 is not None and px4.node is not None
        self._node = px4.node.name
        self._px4_gid = _gid_of(self._node)
        for name in need:
            tok = graph.subscribes(name)
            assert tok is not None
            lay = graph.layout(tok)
            self._pubs[name] = (session.publisher(tok.data_key), lay)
            self._templates[name] = cdr.zeros(lay)
        pubs = [p for p, _ in self._pubs.values()]
        if not await wait_for(lambda: all(p.matched.is_set() for p in pubs), timeout):
            late = [n for n, (p, _) in self._pubs.items() if not p.matched.is_set()]
            raise VehicleError(f"zenoh: PX4 declares {', '.join(late)} but its subscriber never matched this app's "
                               f"publisher within {timeout:g} s (a router between them that does not forward?)")
        if not await wait_for(lambda: self.last_rate_t is not None, timeout):
            raise VehicleError(f"PX4 declares /fmu/out/{HEALTH_TOPIC} but no sample arrived within {timeout:g} s: "
                               "is its zenoh module publishing (PX4 shell 'zenoh status')?")
        say(f"zenoh: PX4 {self._node} subscribes {', '.join(need)}; {HEALTH_TOPIC} arriving")

    def _from_px4(self, sample: Px4Sample) -> bool:
        """The sample comes from the PX4 this app is bound to (its attachment's gid is PX4's node guid)."""
        att = sample.attachment
        if self._px4_gid is not None and att is not None and att.gid == self._px4_gid:
            return True
        self.ignored += 1
        return False

    def _on_rates(self, sample: Px4Sample) -> None:
        if not self._from_px4(sample):
            return
        t = sample.values["timestamp_sample"] * 1e-6
        if self.last_rate_t is None or t > self.last_rate_t:
            self.last_rate_t = t
            self._rate_local = time.monotonic()
        self.rate_samples += 1

    def _on_echo(self, sample: Px4Sample) -> None:
        """PX4's /fmu/out/vehicle_torque_setpoint: uORB instance 0, which in thrust_and_torque is what the app sent
        (its timestamp_sample passes through PX4)."""
        if not self._from_px4(sample):
            return
        t_us = int(sample.values["timestamp_sample"])
        if t_us in self._sent_stamps:
            self.echoes += 1
            t = t_us * 1e-6
            if self.last_echo_t is None or t > self.last_echo_t:
                if self.last_echo_t is not None:
                    self.echo_gap_max = max(self.echo_gap_max, t - self.last_echo_t)
                self.last_echo_t = t
            if sample.attachment is not None:
                heard = sample.attachment.px4_time_us * 1e-6
                self._echo_heard = heard if self._echo_heard is None else max(self._echo_heard, heard)
                self.to_px4_max = max(self.to_px4_max, heard - t)

    def _on_mode(self, sample: Px4Sample) -> None:
        if self._from_px4(sample):
            self.control_mode = sample.values

    # ------------------------------------------------------------------ flight
    def fault(self, t: float, in_offboard: bool) -> str | None:
        """Why the Zenoh path is not healthy at vehicle time ``t`` [s] (None: healthy); the round trip is judged
        only ``in_offboard`` (PX4 runs its own torque setpoint in every other mode)."""
        px4 = self.graph.px4
        if self._node is not None and (px4 is None or px4.node is None or px4.node.name != self._node):
            return "PX4's Zenoh session is gone (its liveliness token was withdrawn): no setpoint reaches it"
        last, local = self.last_rate_t, self._rate_local
        silent = self.silence_floor <= 0.0 or local is None or time.monotonic() - local >= self.silence_floor
        if last is not None and t - last > self.stale_after and silent:
            return (f"no {HEALTH_TOPIC} from PX4 over Zenoh for {t - last:.3f} s (limit {self.stale_after:.3f} s): "
                    "the router stopped forwarding, or PX4's session is gone")
        echo, sent = self.last_echo_t, self._last_sent_t
        if in_offboard and echo is not None and sent is not None:
            self.echo_age_max = max(self.echo_age_max, sent - echo)
        # The echo is judged missing only while PX4's rates, over the same session, arrive stamped more than the
        # limit past it: PX4 was heard publishing all along, so the app's own receive path is not what stopped (a
        # Zenoh delivery thread descheduled for 40 ms holds back both flows alike; in lockstep that is 0.25 s of a
        # clock running 6x). A stall of both flows is the rates' rule above.
        heard_past = last is not None and echo is not None and last - echo > self.stale_after
        if in_offboard and echo is not None and sent is not None and sent - echo > self.stale_after and heard_past:
            heard = self._echo_heard
            if heard is not None and t - heard < ECHO_STILL_HEARD_S:
                # echoes still arrive, of old setpoints: the link to PX4 queues (BLOCK congestion control backs up
                # when PX4 or the network cannot keep up), so PX4 acts on setpoints that old
                return (f"PX4 is taking the app's torque setpoints {sent - echo:.3f} s late (limit "
                        f"{self.stale_after:.3f} s; its /fmu/out/{ECHO_TOPIC} echoes them that late): the link to PX4 "
                        "is queueing (PX4 or the network cannot keep up with the setpoint rate)")
            return (f"PX4 has taken none of the app's torque setpoints for {sent - echo:.3f} s (limit "
                    f"{self.stale_after:.3f} s; its /fmu/out/{ECHO_TOPIC} no longer carries them): the router "
                    "stopped forwarding to PX4")
        return None

    def bypassed(self) -> bool | None:
        """PX4's ``vehicle_control_mode`` says offboard with its rate and attitude controllers off and its allocator
        on (torque) or off too (motors) (None: not known)."""
        m = self.control_mode
        if m is None:
            return None
        return bool(m.get("flag_control_offboard_enabled") and not m.get("flag_control_rates_enabled")
                    and not m.get("flag_control_attitude_enabled")
                    and bool(m.get("flag_control_allocation_enabled", True)) == (self.kind == "torque"))

    def send(self, sp: Setpoint) -> None:
        """Publish ``sp`` (kind ``torque`` or ``motors``) after its ``offboard_control_mode``.

        Raises
        ------
        VehicleError
            A value does not encode (non-finite, out of range): nothing of this setpoint is published.
        """
        t_us = round(sp.t * 1e6)
        v = sp.values
        msgs: list[tuple[str, dict[str, Any]]] = []
        if self._ocm_t is None or not sp.t - OCM_PERIOD_S < self._ocm_t <= sp.t:
            msgs.append(("offboard_control_mode", {"timestamp": t_us, "thrust_and_torque": self.kind == "torque",
                                                   "direct_actuator": self.kind == "motors"}))
        if self.kind == "torque":
            stamp = {"timestamp": t_us, "timestamp_sample": t_us}
            msgs.append(("vehicle_thrust_setpoint", {**stamp, "xyz": (0.0, 0.0, -v[3])}))
            msgs.append(("vehicle_torque_setpoint", {**stamp, "xyz": (v[0], v[1], v[2])}))
        else:
            msgs.append(("actuator_motors", {"timestamp": t_us, "timestamp_sample": t_us,
                                             "control": (v[0], v[1], v[2], v[3]) + (0.0,) * 8}))
        try:
            out = []
            for name, values in msgs:
                pub, lay = self._pubs[name]
                full = dict(self._templates[name])
                full.update(values)
                out.append((pub, cdr.encode(lay, full, trailing=cdr.SEND_TRAILING_PAD)))
        except cdr.CdrError as exc:
            self.refused += 1
            raise VehicleError(f"zenoh: refusing to publish a setpoint: {exc}") from None
        for pub, payload in out:
            self._seq += 1
            pub.put(payload, cdr.encode_attachment(cdr.Attachment(self._seq, t_us, self._gid)))
        if msgs[0][0] == "offboard_control_mode":
            self._ocm_t = sp.t
        self.sent += 1
        if not sp.neutral:
            self._sent_stamps.append(t_us)
            self._last_sent_t = sp.t

    # ------------------------------------------------------------------ end
    def summary(self) -> dict[str, Any]:
        """Figures for the run's summary."""
        pubs = {name: {"puts": p.stats.puts, "errors": p.stats.errors, "max_put_ms": round(p.stats.max_put_s * 1e3, 3),
                       "slow_puts": p.stats.slow_puts} for name, (p, _) in self._pubs.items()}
        subs = ({s.key: {"received": s.received, "refused": s.refused} for s in self.session.subscribers}
                if self.session is not None else {})
        return {"endpoint": self.config.endpoint, "mode": self.config.mode, "px4": self._node,
                "setpoints": self.sent, "refused": self.refused, "rate_samples": self.rate_samples,
                "echoed_setpoints": self.echoes, "echo_gap_max_ms": round(self.echo_gap_max * 1e3, 3),
                "echo_age_max_ms": round(self.echo_age_max * 1e3, 3),
                "stamp_to_px4_max_ms": round(self.to_px4_max * 1e3, 3),
                "bypassed": self.bypassed(), "publishers": pubs, "subscribers": subs, "ignored_samples": self.ignored,
                "tokens_ignored": self.graph.ignored}

    async def close(self) -> None:
        """Close the session (PX4's zenoh-pico client does not reconnect to a router that went: restart PX4)."""
        if self.session is not None:
            await self.session.close()
