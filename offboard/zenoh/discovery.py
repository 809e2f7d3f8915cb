"""What a PX4 on the Zenoh bridge offers, from its liveliness tokens, and what is missing with the exact fix.

:class:`Px4ZenohGraph` takes every token seen (``observe``: a put adds, a delete removes) and holds, per PX4
session (Zenoh id), the topics PX4 subscribes (``MS``, its inputs ``/fmu/in/<name>``) and publishes (``MP``, its
outputs ``/fmu/out/<name>``) with their types and hashes. :meth:`Px4ZenohGraph.check` says what a flight needs
and does not have, each with the command that fixes it; :func:`discover` waits on a session until nothing is
missing or the timeout has passed.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from offboard.zenoh.cdr import LAYOUTS, Layout, UnknownLayoutError, layout_for
from offboard.zenoh.keys import NodeToken, TokenError, TopicToken, parse_token

if TYPE_CHECKING:
    from offboard.zenoh.session import LivelinessEvent, ZenohSession

__all__ = [
    "DiscoveryResult",
    "Missing",
    "Px4Session",
    "Px4ZenohGraph",
    "discover",
    "known_hashes",
    "silent_output_fix",
]

log = logging.getLogger(__name__)

DEFAULT_PORT = 7447


@dataclass(frozen=True)
class Missing:
    """One thing a flight needs that the PX4 graph lacks.

    Parameters
    ----------
    kind : {"session", "input", "output", "layout", "sessions"}
        No PX4 session; an input PX4 does not subscribe; an output it does not publish; a type hash whose layout
        this app does not know; more than one PX4 session at once.
    topic : str
        The topic concerned (``/fmu/in/vehicle_torque_setpoint``), empty for a session.
    problem : str
        What is wrong.
    fix : str
        What to do, with the exact PX4 shell command where there is one.
    """

    kind: Literal["session", "input", "output", "layout", "sessions"]
    topic: str
    problem: str
    fix: str

    def __str__(self) -> str:
        return f"{self.problem}: {self.fix}"


@dataclass
class Px4Session:
    """One PX4 seen on the bridge: its Zenoh id, node token and topic tokens (by topic)."""

    zid: str
    node: NodeToken | None = None
    subscribes: dict[str, TopicToken] = field(default_factory=dict)
    publishes: dict[str, TopicToken] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        """No token of this session is alive."""
        return self.node is None and not self.subscribes and not self.publishes


def _this_host(endpoint: str | None) -> str:
    if not endpoint:
        return f"tcp/<this host>:{DEFAULT_PORT}"
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::", ""):
        host = "<this host>"
    return f"{proto}/{host}:{port or DEFAULT_PORT}"


def silent_output_fix(name: str) -> str:
    """The fix when PX4 declares output ``name`` but no sample of it arrives."""
    if name == "vehicle_odometry":
        return (
            "PX4 declares /fmu/out/vehicle_odometry but sends none: started at boot, its zenoh module owns uORB "
            "vehicle_odometry instance 0 through the default sub.csv lines /fmu/in/vehicle_mocap_odometry and "
            "/fmu/in/vehicle_visual_odometry; map them to vehicle_mocap_odometry / vehicle_visual_odometry in "
            "<PX4 working dir>/zenoh/sub.csv (or delete them), then restart PX4"
        )
    return f"PX4 declares /fmu/out/{name} but sends none: check that the uORB topic {name} is published on PX4"


class Px4ZenohGraph:
    """The PX4 sessions on a Zenoh network, from their liveliness tokens.

    Feed it with :meth:`observe` (or :meth:`on_event` from :meth:`ZenohSession.watch_liveliness`). Tokens of
    other nodes and of other kinds are counted in :attr:`ignored` and otherwise left alone.
    """

    def __init__(self) -> None:
        self.sessions: dict[str, Px4Session] = {}
        self.ignored = 0
        self.changes = 0

    def observe(self, key: str, alive: bool = True) -> None:
        """Take one token: ``alive`` (a put) adds it, not ``alive`` (a delete: its session left) removes it."""
        try:
            token = parse_token(key)
        except TokenError:
            self.ignored += 1
            return
        if isinstance(token, NodeToken):
            if not token.is_px4:
                self.ignored += 1
                return
            sess = self.sessions.setdefault(token.zid, Px4Session(token.zid))
            sess.node = token if alive else None
        else:
            if not token.node.startswith("px4_"):
                self.ignored += 1
                return
            sess = self.sessions.setdefault(token.zid, Px4Session(token.zid))
            table = sess.subscribes if token.role == "MS" else sess.publishes
            if alive:
                table[token.topic] = token
            else:
                table.pop(token.topic, None)
        if sess.empty:
            del self.sessions[sess.zid]
        self.changes += 1

    def on_event(self, event: LivelinessEvent) -> None:
        """:meth:`observe` for a :class:`offboard.zenoh.session.LivelinessEvent`."""
        self.observe(event.key, event.alive)

    @property
    def px4(self) -> Px4Session | None:
        """The PX4 session with a node token, if exactly one is alive."""
        live = [s for s in self.sessions.values() if s.node is not None]
        return live[0] if len(live) == 1 else None

    def subscribes(self, name: str) -> TopicToken | None:
        """PX4's subscriber token of input ``/fmu/in/<name>``, if the one PX4 declares it."""
        px4 = self.px4
        return None if px4 is None else px4.subscribes.get(f"/fmu/in/{name}")

    def publishes(self, name: str) -> TopicToken | None:
        """PX4's publisher token of output ``/fmu/out/<name>``, if the one PX4 declares it."""
        px4 = self.px4
        return None if px4 is None else px4.publishes.get(f"/fmu/out/{name}")

    def layout(self, token: TopicToken) -> Layout:
        """The layout of ``token``'s type hash (:class:`UnknownLayoutError` if this app does not know it)."""
        return layout_for(token.type_name, token.type_hash)

    def check(
        self, required_inputs: Iterable[str], required_outputs: Iterable[str], *, endpoint: str | None = None
    ) -> list[Missing]:
        """What a flight needs and the graph lacks, each with its fix; empty when everything is there.

        Parameters
        ----------
        required_inputs : iterable of str
            uORB names the app sends (``offboard_control_mode``, ``vehicle_thrust_setpoint``, …): PX4 must
            subscribe ``/fmu/in/<name>``.
        required_outputs : iterable of str
            uORB names the app reads (``vehicle_angular_velocity``, ``vehicle_odometry``, …): PX4 must publish
            ``/fmu/out/<name>``.
        endpoint : str, optional
            Where this app's router listens (``tcp/0.0.0.0:7447``), for the fix of a missing session.
        """
        live = [s for s in self.sessions.values() if s.node is not None]
        if not live:
            return [
                Missing(
                    "session",
                    "",
                    "no PX4 zenoh session seen",
                    "start PX4's zenoh module (`zenoh start`, or ZENOH_ENABLE=1) with net.txt "
                    f"`client;{_this_host(endpoint)}`; PX4 does not reconnect after a router restart: restart PX4",
                )
            ]
        if len(live) > 1:
            zids = ", ".join(sorted(s.zid for s in live))
            return [
                Missing(
                    "sessions",
                    "",
                    f"{len(live)} PX4 zenoh sessions at once ({zids})",
                    "connect one PX4 to this router (or give each vehicle its own ROS domain)",
                )
            ]
        missing: list[Missing] = []
        for name in required_inputs:
            topic = f"/fmu/in/{name}"
            token = self.subscribes(name)
            if token is None:
                missing.append(
                    Missing(
                        "input",
                        topic,
                        f"PX4 does not subscribe {topic}",
                        f"on PX4's shell `zenoh config add subscriber {topic} {name}`, then restart zenoh "
                        "(`zenoh stop`, `zenoh start`)",
                    )
                )
            else:
                missing.extend(self._layout_missing(token))
        for name in required_outputs:
            topic = f"/fmu/out/{name}"
            token = self.publishes(name)
            if token is None:
                missing.append(
                    Missing(
                        "output",
                        topic,
                        f"PX4 does not publish {topic}",
                        f"on PX4's shell `zenoh config add publisher {topic} {name}`, then restart zenoh "
                        "(`zenoh stop`, `zenoh start`)",
                    )
                )
            else:
                missing.extend(self._layout_missing(token))
        return missing

    def _layout_missing(self, token: TopicToken) -> list[Missing]:
        try:
            self.layout(token)
        except UnknownLayoutError as exc:
            return [
                Missing(
                    "layout",
                    token.topic,
                    f"{token.topic}: {token.type_name} RIHS01_{token.type_hash} is unknown",
                    f"this PX4's message layout is not known to this version of the app ({exc})",
                )
            ]
        return []


@dataclass
class DiscoveryResult:
    """What :func:`discover` found: the graph (kept up to date while the session lives) and what is missing."""

    graph: Px4ZenohGraph
    missing: list[Missing]
    waited_s: float

    @property
    def ok(self) -> bool:
        """Nothing is missing."""
        return not self.missing


async def discover(
    session: ZenohSession,
    required_inputs: Iterable[str],
    required_outputs: Iterable[str],
    *,
    timeout_s: float = 10.0,
    endpoint: str | None = None,
) -> DiscoveryResult:
    """Watch PX4's liveliness tokens on ``session`` until nothing required is missing, or ``timeout_s`` [s].

    The wait is in wall time (no vehicle clock exists before PX4 is found) and wakes on every token, never
    polls. The liveliness subscriber stays declared (the graph keeps following PX4) until the session closes.
    """
    if not timeout_s > 0:
        raise ValueError(f"timeout_s must be positive, got {timeout_s}")
    inputs, outputs = tuple(required_inputs), tuple(required_outputs)
    graph = Px4ZenohGraph()
    changed = asyncio.Event()

    def on_event(event: LivelinessEvent) -> None:
        graph.on_event(event)
        changed.set()

    start = time.monotonic()
    session.watch_liveliness(on_event)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    missing = graph.check(inputs, outputs, endpoint=endpoint)
    while missing:
        remaining = deadline - loop.time()
        if remaining <= 0:
            break
        try:
            await asyncio.wait_for(changed.wait(), remaining)
        except TimeoutError:
            break
        changed.clear()
        missing = graph.check(inputs, outputs, endpoint=endpoint)
    missing = graph.check(inputs, outputs, endpoint=endpoint)
    for m in missing:
        log.warning("zenoh: %s", m)
    return DiscoveryResult(graph, missing, time.monotonic() - start)


def known_hashes() -> dict[str, list[str]]:
    """The RIHS01 hashes this app knows, by type name (for a report)."""
    out: dict[str, list[str]] = {}
    for h, lay in LAYOUTS.items():
        out.setdefault(lay.type_name, []).append(h)
    return out
