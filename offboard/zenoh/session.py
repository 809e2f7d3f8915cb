"""The app's Zenoh session on asyncio: a router PX4's zenoh-pico client connects to, or a client of a zenohd.

PX4's zenoh module is a client (``net.txt``: ``client;tcp/<companion>:7447``), so the app is normally the router,
listening on ``tcp/0.0.0.0:7447`` with multicast scouting off; with a zenohd already running it is a client of
it. ``eclipse-zenoh`` is an optional extra, imported only when a session opens::

    session = await ZenohSession.open(ZenohSessionConfig())           # router on tcp/0.0.0.0:7447
    session.watch_liveliness(graph.on_event)                          # PX4's tokens, with history
    pub = session.publisher(token.data_key)                           # CongestionControl.BLOCK, express
    pub.put(payload, attachment)
    session.subscribe(key, on_sample)                                 # on_sample(Px4Sample) on the loop
    await session.close()

Zenoh calls back on its own threads; every callback here is posted to the asyncio loop that opened the session
(``loop.call_soon_threadsafe``) so the app's code runs on one thread. A sample is decoded on Zenoh's thread
(:mod:`offboard.zenoh.cdr`, layout from the key's type hash) and handed over with its arrival time; one that
does not decode is refused, counted and logged, never handed over.

Publishing uses ``CongestionControl.BLOCK``: with zenoh's default DROP a router was seen to stop forwarding to
PX4's client for good after 0.5-17 s. BLOCK means ``put`` waits while the link's queue is full, at most
``block_limit_s`` (then zenoh closes the link). Measured on loopback (router publisher, subscriber in another
process, 2-core machine at load average 7-8): one put every 2 ms took 26 µs at the median, 0.54 ms at the 99th
percentile, 3.2 ms at most (2500 puts); 20000 back-to-back puts 20 µs, 2.4 ms, 14 ms. :class:`PublisherStats`
records every put's duration so a caller sees a slow link (``max_put_s``, ``slow_puts``) instead of guessing.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Literal

from offboard.zenoh.cdr import Attachment, CdrError, Layout, decode, decode_attachment, layout_for
from offboard.zenoh.keys import TokenError, parse_data_key

__all__ = [
    "LivelinessEvent",
    "PublisherStats",
    "Px4Sample",
    "SubscriberStats",
    "ZenohPublisher",
    "ZenohSession",
    "ZenohSessionConfig",
    "ZenohSessionError",
    "ZenohUnavailableError",
    "import_zenoh",
]

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'idapbc-offboard[zenoh]'"
SLOW_PUT_S = 1e-3  # a put longer than this is counted as slow


class ZenohUnavailableError(ImportError):
    """The optional ``eclipse-zenoh`` package is not installed."""


class ZenohSessionError(RuntimeError):
    """A Zenoh session could not open (endpoint in use, no router to connect to) or is closed."""


def import_zenoh() -> ModuleType:
    """The ``zenoh`` module, or a :class:`ZenohUnavailableError` that says how to install it."""
    try:
        import zenoh
    except ImportError as exc:
        raise ZenohUnavailableError(
            f"the Zenoh bridge needs eclipse-zenoh, which is not installed: {INSTALL_HINT}"
        ) from exc
    return zenoh


_PROTOCOLS = ("tcp", "udp", "tls", "quic")


def _check_endpoint(endpoint: str) -> str:
    proto, sep, rest = endpoint.partition("/")
    host, colon, port = rest.rpartition(":")
    if not sep or proto not in _PROTOCOLS or not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(
            f"zenoh endpoint {endpoint!r} must be <protocol>/<host>:<port> with protocol one of {_PROTOCOLS} and a "
            "port 1..65535, e.g. tcp/0.0.0.0:7447"
        )
    return endpoint


@dataclass(frozen=True)
class ZenohSessionConfig:
    """How the app's session joins the Zenoh network.

    Parameters
    ----------
    mode : {"router", "client"}
        ``router``: listen on ``endpoint`` (PX4's zenoh-pico client connects to it); ``client``: connect to a
        router (zenohd) at ``endpoint``.
    endpoint : str
        ``tcp/0.0.0.0:7447`` (listen on every interface, PX4's default port) or ``tcp/<router host>:7447``.
    multicast_scouting : bool
        Zenoh's multicast scouting (off: PX4 connects to a fixed locator, and scouting only finds strangers).
    block_limit_s : float
        The longest a ``CongestionControl.BLOCK`` put waits for room in a full link queue [s]; past it zenoh
        closes the link (zenoh's ``wait_before_close``, default 5 s, the setting the flights were measured
        with). PX4 does not reconnect after that: it loses the offboard signal and fails safe on its own.
    """

    mode: Literal["router", "client"] = "router"
    endpoint: str = "tcp/0.0.0.0:7447"
    multicast_scouting: bool = False
    block_limit_s: float = 5.0

    def __post_init__(self) -> None:
        if self.mode not in ("router", "client"):
            raise ValueError(f"zenoh mode {self.mode!r} must be 'router' (PX4 connects here) or 'client'")
        _check_endpoint(self.endpoint)
        if not 0.001 <= self.block_limit_s <= 60.0:
            raise ValueError(f"block_limit_s {self.block_limit_s} must be 0.001..60 s (zenoh's default: 5)")

    def to_zenoh(self, zenoh: ModuleType) -> Any:
        """The ``zenoh.Config`` of this configuration."""
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        where = "listen/endpoints" if self.mode == "router" else "connect/endpoints"
        cfg.insert_json5(where, json.dumps([self.endpoint]))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        cfg.insert_json5(
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            json.dumps(round(self.block_limit_s * 1e6)),
        )
        return cfg


@dataclass(frozen=True)
class LivelinessEvent:
    """A liveliness token appearing (``alive``) or going (its session closed or undeclared it).

    ``arrival_ns`` is ``time.monotonic_ns()`` on Zenoh's thread when the token arrived.
    """

    key: str
    alive: bool
    arrival_ns: int


@dataclass(frozen=True)
class Px4Sample:
    """One decoded sample of a PX4 topic.

    Parameters
    ----------
    key : str
        The data key it arrived on.
    topic : str
        ``/fmu/out/<name>`` (or ``/fmu/in/<name>``).
    layout : Layout
        The layout its type hash names.
    values : dict
        The decoded fields (:func:`offboard.zenoh.cdr.decode`).
    attachment : Attachment or None
        PX4's attachment (sequence, PX4 time [µs], gid); None if the sender put none or not PX4's form.
    arrival_ns : int
        ``time.monotonic_ns()`` on Zenoh's thread when it arrived.
    delivered_ns : int
        ``time.monotonic_ns()`` on the loop when the callback ran.
    """

    key: str
    topic: str
    layout: Layout
    values: dict[str, Any]
    attachment: Attachment | None
    arrival_ns: int
    delivered_ns: int


@dataclass
class PublisherStats:
    """Durations of a publisher's puts [s] (wall, ``time.perf_counter``)."""

    puts: int = 0
    total_put_s: float = 0.0
    max_put_s: float = 0.0
    slow_puts: int = 0  # puts longer than SLOW_PUT_S
    errors: int = 0

    @property
    def mean_put_s(self) -> float:
        """Mean duration of a put [s]; 0 before the first."""
        return self.total_put_s / self.puts if self.puts else 0.0


class ZenohPublisher:
    """A publisher on one key with ``CongestionControl.BLOCK`` and ``express=True``.

    ``matched`` is set (an ``asyncio.Event``) while a subscriber matches the key (PX4 subscribes it): zenoh drops
    what is put before a subscriber is known, so a caller that must not lose the first samples waits for it.
    """

    def __init__(self, key: str, handle: Any, session: ZenohSession) -> None:
        self.key = key
        self._handle = handle
        self.stats = PublisherStats()
        self._closed = False
        self.matched = asyncio.Event()

        def on_matching(status: Any) -> None:
            session._post(self._set_matched, bool(status.matching))

        self._listener = handle.declare_matching_listener(on_matching)
        if handle.matching_status.matching:
            self.matched.set()

    def _set_matched(self, matching: bool) -> None:
        if matching:
            self.matched.set()
        else:
            self.matched.clear()

    @property
    def congestion_control(self) -> Any:
        """The zenoh publisher's congestion control (``CongestionControl.BLOCK``)."""
        return self._handle.congestion_control

    def put(self, payload: bytes, attachment: bytes | None = None) -> bool:
        """Send one sample; False (logged, counted) if zenoh refused it or the publisher is closed."""
        if self._closed:
            self.stats.errors += 1
            return False
        t0 = time.perf_counter()
        try:
            self._handle.put(payload, attachment=attachment)
        except Exception as exc:  # zenoh raises its own ZError
            self.stats.errors += 1
            if self.stats.errors in (1, 10, 100, 1000):
                log.warning("zenoh: put on %s failed (%s), %d failures so far", self.key, exc, self.stats.errors)
            return False
        dt = time.perf_counter() - t0
        st = self.stats
        st.puts += 1
        st.total_put_s += dt
        st.max_put_s = max(st.max_put_s, dt)
        if dt > SLOW_PUT_S:
            st.slow_puts += 1
        return True

    def close(self) -> None:
        """Undeclare the publisher (idempotent)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._listener.undeclare()
            with contextlib.suppress(Exception):
                self._handle.undeclare()


@dataclass
class SubscriberStats:
    """A subscriber's counts: samples handed over, refused, and how often each refusal reason occurred."""

    key: str
    received: int = 0
    refused: int = 0
    reasons: dict[str, int] = field(default_factory=dict)


class ZenohSession:
    """One Zenoh session bound to the asyncio loop that opened it (see the module's docstring)."""

    def __init__(self, zenoh: ModuleType, handle: Any, config: ZenohSessionConfig, loop: asyncio.AbstractEventLoop):
        self._zenoh = zenoh
        self._handle = handle
        self.config = config
        self._loop = loop
        self._entities: list[Any] = []
        self._publishers: list[ZenohPublisher] = []
        self.subscribers: list[SubscriberStats] = []
        self._closed = False

    @classmethod
    async def open(cls, config: ZenohSessionConfig | None = None) -> ZenohSession:
        """Open a session (in a worker thread: zenoh's open takes about 0.5 s for a router).

        Raises
        ------
        ZenohUnavailableError
            eclipse-zenoh is not installed.
        ZenohSessionError
            The endpoint is taken, malformed for zenoh, or (client) no router answers there.
        """
        config = config or ZenohSessionConfig()
        zenoh = import_zenoh()
        loop = asyncio.get_running_loop()
        try:
            handle = await asyncio.to_thread(zenoh.open, config.to_zenoh(zenoh))
        except Exception as exc:
            what = "listen on" if config.mode == "router" else "connect to a router at"
            raise ZenohSessionError(f"zenoh could not {what} {config.endpoint}: {exc}") from exc
        log.info("zenoh: %s session %s on %s", config.mode, handle.zid(), config.endpoint)
        return cls(zenoh, handle, config, loop)

    async def __aenter__(self) -> ZenohSession:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def zid(self) -> str:
        """This session's Zenoh id (hex)."""
        return str(self._handle.zid())

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` ran."""
        return self._closed

    def _require_open(self) -> None:
        if self._closed:
            raise ZenohSessionError("the zenoh session is closed")

    def _post(self, fn: Callable[..., None], *args: Any) -> None:
        # Runs on zenoh's thread: never raise into it. A closed loop (the app is shutting down) drops the event.
        if self._closed:
            return
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._run_callback, fn, args)

    def _run_callback(self, fn: Callable[..., None], args: tuple[Any, ...]) -> None:
        if self._closed:
            return
        try:
            fn(*args)
        except Exception:
            log.exception("zenoh: callback %r failed", fn)

    def watch_liveliness(
        self, callback: Callable[[LivelinessEvent], None], key: str = "@ros2_lv/**", *, history: bool = True
    ) -> None:
        """Call ``callback(LivelinessEvent)`` on the loop for every token under ``key``, those alive already
        included (``history``)."""
        self._require_open()
        sample_kind = self._zenoh.SampleKind

        def on_token(sample: Any) -> None:
            arrival = time.monotonic_ns()
            event = LivelinessEvent(str(sample.key_expr), sample.kind == sample_kind.PUT, arrival)
            self._post(callback, event)

        sub = self._handle.liveliness().declare_subscriber(key, on_token, history=history)
        self._entities.append(sub)

    def declare_token(self, key: str) -> Any:
        """Declare a liveliness token (alive until undeclared or the session closes); returns it."""
        self._require_open()
        token = self._handle.liveliness().declare_token(key)
        self._entities.append(token)
        return token

    def publisher(self, key: str) -> ZenohPublisher:
        """A publisher on ``key`` with ``CongestionControl.BLOCK`` and ``express=True``."""
        self._require_open()
        handle = self._handle.declare_publisher(
            key, congestion_control=self._zenoh.CongestionControl.BLOCK, express=True
        )
        pub = ZenohPublisher(key, handle, self)
        self._publishers.append(pub)
        return pub

    def subscribe(
        self,
        key: str,
        callback: Callable[[Px4Sample], None],
        *,
        allow_nonfinite: bool | Collection[str] = False,
    ) -> SubscriberStats:
        """Call ``callback(Px4Sample)`` on the loop for every sample under ``key`` (wildcards allowed) that decodes.

        The layout of each sample comes from its own key's type hash (cached per key); a key that is not a PX4
        data key, an unknown hash, a payload that does not decode or a non-finite value outside
        ``allow_nonfinite`` is refused: counted in the returned state's ``refused``/``reasons`` and logged the
        first time for each reason. A missing or foreign attachment gives ``attachment=None``.
        """
        self._require_open()
        state = SubscriberStats(key)
        layouts: dict[str, tuple[str, Layout] | str] = {}

        def refuse(skey: str, reason: str) -> None:
            state.refused += 1
            n = state.reasons.get(reason, 0) + 1
            state.reasons[reason] = n
            if n == 1:
                log.warning("zenoh: refused a sample on %s: %s", skey, reason)

        def on_sample(sample: Any) -> None:
            arrival = time.monotonic_ns()
            skey = str(sample.key_expr)
            entry = layouts.get(skey)
            if entry is None:
                try:
                    dk = parse_data_key(skey)
                    entry = (dk.topic, layout_for(dk.type_name, dk.type_hash))
                except (TokenError, CdrError) as exc:
                    entry = str(exc)
                layouts[skey] = entry
            if isinstance(entry, str):
                refuse(skey, entry)
                return
            topic, layout = entry
            try:
                values = decode(layout, sample.payload.to_bytes(), allow_nonfinite=allow_nonfinite)
            except CdrError as exc:
                refuse(skey, str(exc))
                return
            att = None
            raw = sample.attachment
            if raw is not None:
                with contextlib.suppress(CdrError):
                    att = decode_attachment(raw.to_bytes())
            state.received += 1
            self._post(self._deliver, callback, skey, topic, layout, values, att, arrival)

        sub = self._handle.declare_subscriber(key, on_sample)
        self._entities.append(sub)
        self.subscribers.append(state)
        return state

    @staticmethod
    def _deliver(
        callback: Callable[[Px4Sample], None],
        key: str,
        topic: str,
        layout: Layout,
        values: dict[str, Any],
        att: Attachment | None,
        arrival: int,
    ) -> None:
        callback(Px4Sample(key, topic, layout, values, att, arrival, time.monotonic_ns()))

    async def close(self) -> None:
        """Undeclare everything and close the session (idempotent); callbacks still queued are dropped."""
        if self._closed:
            return
        self._closed = True
        for pub in self._publishers:
            pub.close()
        for ent in reversed(self._entities):
            with contextlib.suppress(Exception):
                ent.undeclare()
        self._entities.clear()
        try:
            await asyncio.to_thread(self._handle.close)
        except Exception as exc:
            log.warning("zenoh: closing the session failed: %s", exc)
