"""A real Zenoh router in the test process, standing in for the app's: it takes PX4's liveliness tokens and
outputs (decoded with the app's codec) and publishes PX4's inputs on the keys PX4's ``MS`` tokens name. Zenoh
calls back on its own threads; everything is handed to the asyncio loop that opened the router."""

from __future__ import annotations

import asyncio
import json
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from offboard.zenoh.cdr import decode, decode_attachment, encode, layout_for, zeros
from offboard.zenoh.keys import TopicToken, parse_data_key, parse_token
from tests.e2e.harness import zenoh_endpoint

WALL = 60.0  # s, bound on every wait (a loaded 2-core machine)


free_endpoint = zenoh_endpoint  # ``tcp/127.0.0.1:<a free port>`` (never 7447, a real PX4's and the app's default)


@dataclass
class Sample:
    """One received output: ``values`` decoded, the attachment's sequence and PX4 time [µs], the payload size."""

    name: str
    values: dict[str, Any]
    sequence: int
    px4_time_us: int
    size: int


@dataclass
class Router:
    """The router (see the module docstring). ``on_sample`` is called on the loop for every output sample."""

    endpoint: str
    loop: asyncio.AbstractEventLoop
    session: Any = None
    tokens: dict[str, TopicToken | Any] = field(default_factory=dict)
    samples: dict[str, list[Sample]] = field(default_factory=dict)
    on_sample: Callable[[Sample], None] | None = None
    _waiters: list[tuple[Callable[[], bool], asyncio.Future]] = field(default_factory=list)
    _pubs: dict[str, Any] = field(default_factory=dict)
    _keep: list[Any] = field(default_factory=list)

    @classmethod
    def open(cls, endpoint: str) -> Router:
        r = cls(endpoint, asyncio.get_running_loop())
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"router"')
        cfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        r.session = zenoh.open(cfg)
        r._keep.append(r.session.liveliness().declare_subscriber(
            "@ros2_lv/**", lambda s: r._post(r._on_token, str(s.key_expr), s.kind == zenoh.SampleKind.PUT),
            history=True))
        r._keep.append(r.session.declare_subscriber(
            "*/fmu/out/*/*/*", lambda s: r._post(r._on_data, str(s.key_expr), s.payload.to_bytes(),
                                                  s.attachment.to_bytes() if s.attachment is not None else None)))
        return r

    def _post(self, fn: Callable[..., None], *args: Any) -> None:
        if not self.loop.is_closed():
            self.loop.call_soon_threadsafe(fn, *args)

    def _on_token(self, key: str, put: bool) -> None:
        if put:
            self.tokens[key] = parse_token(key)
        else:
            self.tokens.pop(key, None)
        self._check()

    def _on_data(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        dk = parse_data_key(key)
        name = dk.topic.rsplit("/", 1)[1]
        att = decode_attachment(attachment)
        s = Sample(name, decode(layout_for(dk.type_name, dk.type_hash), payload), att.sequence, att.px4_time_us,
                   len(payload))
        self.samples.setdefault(name, []).append(s)
        if self.on_sample is not None:
            self.on_sample(s)
        self._check()

    def _check(self) -> None:
        for pred, fut in list(self._waiters):
            if not fut.done() and pred():
                fut.set_result(None)
                self._waiters.remove((pred, fut))

    async def until(self, pred: Callable[[], bool], timeout: float = WALL) -> None:
        """Wait until ``pred()`` holds (looked at on every token and sample)."""
        if pred():
            return
        fut = self.loop.create_future()
        self._waiters.append((pred, fut))
        await asyncio.wait_for(fut, timeout)

    def px4_topics(self, role: str) -> dict[str, TopicToken]:
        """PX4's topic tokens of ``role`` (``MS`` inputs, ``MP`` outputs) by topic name."""
        return {t.name: t for t in self.tokens.values()
                if isinstance(t, TopicToken) and t.role == role and t.node.startswith("px4_")}

    def publish(self, name: str, values: dict[str, Any] | None = None, raw: bytes | None = None) -> None:
        """Publish input ``name`` (every field: ``values`` over zeros), or ``raw`` bytes, on PX4's key."""
        tok = self.px4_topics("MS")[name]
        pub = self._pubs.get(name)
        if pub is None:
            pub = self._pubs[name] = self.session.declare_publisher(
                tok.data_key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        if raw is None:
            lay = layout_for(tok.type_name, tok.type_hash)
            raw = encode(lay, {**zeros(lay), **(values or {})})
        pub.put(raw, attachment=struct.pack("<qqB16s", 1, 0, 16, bytes(16)))

    def close(self) -> None:
        self._pubs.clear()
        self._keep.clear()
        if self.session is not None:
            self.session.close()
            self.session = None
