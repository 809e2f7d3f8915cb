"""The app's Zenoh session on real zenoh: a router (the app) and a client (standing in for PX4's zenoh-pico) on
127.0.0.1, PX4's recorded tokens and bytes crossing both ways, refusals, and a clean close."""

from __future__ import annotations

import asyncio
import json
import socket
import sys
import threading

import pytest

from offboard.zenoh.cdr import LAYOUTS, decode, decode_attachment, encode, encode_attachment, zeros
from offboard.zenoh.discovery import Px4ZenohGraph, discover
from offboard.zenoh.keys import TopicToken, output_wildcard, parse_token
from offboard.zenoh.session import (
    Px4Sample,
    ZenohSession,
    ZenohSessionConfig,
    ZenohSessionError,
    ZenohUnavailableError,
)
from tests.zenoh.capture import samples, token_keys

pytest.importorskip("zenoh")
# zenoh's router open waits about 0.5 s and the samples cross real TCP: wall time, little CPU (3 s for 1 CPU-s)
pytestmark = pytest.mark.wall_time("real zenoh sessions on TCP loopback: waits on zenoh's open and the network")

INPUTS = ("offboard_control_mode", "vehicle_thrust_setpoint", "vehicle_torque_setpoint", "actuator_motors")
OUTPUTS = ("vehicle_angular_velocity", "vehicle_odometry", "vehicle_control_mode", "vehicle_status")
WAIT_S = 10.0  # bound on every wait; each ends on its event long before


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _pair() -> tuple[ZenohSession, ZenohSession, str]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = await ZenohSession.open(ZenohSessionConfig("router", endpoint))
    try:
        client = await ZenohSession.open(ZenohSessionConfig("client", endpoint))
    except BaseException:
        await router.close()
        raise
    return router, client, endpoint


async def test_px4s_tokens_and_samples_cross_a_real_router_both_ways():
    router, px4, endpoint = await _pair()
    try:
        assert router.zid != px4.zid
        # PX4 side: its recorded tokens (declared before the app looks: the app sees them through history)
        for key in token_keys():
            px4.declare_token(key)
        found = await discover(router, INPUTS, OUTPUTS, timeout_s=WAIT_S, endpoint=endpoint)
        assert found.ok, found.missing
        # discover returns once the flight's few are in; the history's tokens cross one by one (a CI run returned
        # after 22 of PX4's 24 publishers), so a graph of its own waits on the watch for all of them
        full, all_tokens = Px4ZenohGraph(), asyncio.Event()

        def on_history(event) -> None:
            full.on_event(event)
            if full.px4 is not None and len(full.px4.publishes) == 24:
                all_tokens.set()

        router.watch_liveliness(on_history)
        await asyncio.wait_for(all_tokens.wait(), WAIT_S)
        assert full.px4.zid == found.graph.px4.zid

        # PX4 -> app: recorded angular-velocity bytes on PX4's key, taken by the app with the output wildcard
        recorded = samples("vehicle_angular_velocity")
        loop_thread = threading.get_ident()
        got: list[Px4Sample] = []
        threads: set[int] = set()
        all_in = asyncio.Event()

        def on_sample(sample: Px4Sample) -> None:
            threads.add(threading.get_ident())
            got.append(sample)
            if len(got) == len(recorded):
                all_in.set()

        stats = router.subscribe(output_wildcard("vehicle_angular_velocity"), on_sample)
        out = px4.publisher(recorded[0].key)
        await asyncio.wait_for(out.matched.wait(), WAIT_S)
        for s in recorded:
            assert out.put(s.payload, s.attachment)
        await asyncio.wait_for(all_in.wait(), WAIT_S)
        assert threads == {loop_thread}  # zenoh's thread posted every callback to the loop
        assert stats.received == len(recorded) and stats.refused == 0
        lay = LAYOUTS[recorded[0].key.rsplit("RIHS01_", 1)[1]]
        for s, g in zip(recorded, got, strict=True):
            assert g.key == s.key and g.topic == "/fmu/out/vehicle_angular_velocity" and g.layout is lay
            assert g.values == decode(lay, s.payload)
            assert g.attachment == decode_attachment(s.attachment)
            assert g.arrival_ns <= g.delivered_ns

        # app -> PX4: offboard_control_mode on the key of PX4's subscriber token, BLOCK and express
        token = found.graph.subscribes("offboard_control_mode")
        assert token is not None
        ocm_in: list[Px4Sample] = []
        ocm_event = asyncio.Event()
        px4.subscribe("0/fmu/in/**", lambda s: (ocm_in.append(s), ocm_event.set()))
        pub = router.publisher(token.data_key)
        assert pub.congestion_control == pub._handle.congestion_control.BLOCK
        await asyncio.wait_for(pub.matched.wait(), WAIT_S)
        layout = found.graph.layout(token)
        values = zeros(layout) | {"timestamp": 1000, "thrust_and_torque": True}
        att = decode_attachment(recorded[0].attachment)
        assert pub.put(encode(layout, values), encode_attachment(att))
        await asyncio.wait_for(ocm_event.wait(), WAIT_S)
        (sample,) = ocm_in
        assert sample.values == values and sample.attachment == att and sample.topic == "/fmu/in/offboard_control_mode"
        assert pub.stats.puts == 1 and pub.stats.max_put_s > 0

        # PX4 leaves: its tokens go, the graph says the session is missing
        graph = Px4ZenohGraph()
        seen, gone = asyncio.Event(), asyncio.Event()

        def on_token(event) -> None:  # PX4's node first seen (the watch's history), then gone
            graph.on_event(event)
            if graph.px4 is not None:
                seen.set()
            elif seen.is_set():
                gone.set()

        router.watch_liveliness(on_token)
        # the history in before PX4 leaves: an input token heard ahead of the node's once read as "gone"
        await asyncio.wait_for(seen.wait(), WAIT_S)
        await px4.close()
        await asyncio.wait_for(gone.wait(), WAIT_S)
        assert [m.kind for m in graph.check(INPUTS, OUTPUTS)] == ["session"]
    finally:
        await px4.close()
        await router.close()


async def test_undecodable_samples_are_refused_counted_and_never_handed_over():
    router, px4, _ = await _pair()
    try:
        recorded = samples("vehicle_odometry")
        key = recorded[0].key
        unknown = key.rsplit("RIHS01_", 1)[0] + "RIHS01_" + "1" * 64
        got: list[Px4Sample] = []
        good = asyncio.Event()
        stats = router.subscribe("*/fmu/out/**", lambda s: (got.append(s), good.set()))
        bad_hash = px4.publisher(unknown)
        not_px4 = px4.publisher("0/fmu/out/chatter")
        real = px4.publisher(key)
        for p in (bad_hash, not_px4, real):
            await asyncio.wait_for(p.matched.wait(), WAIT_S)
        assert bad_hash.put(recorded[0].payload)
        assert not_px4.put(b"hello")
        assert real.put(recorded[0].payload[:50])  # truncated
        assert real.put(b"\x00\x00\x00\x00" + recorded[0].payload[4:])  # big-endian header
        assert real.put(recorded[1].payload, b"not an attachment")  # good payload, foreign attachment
        await asyncio.wait_for(good.wait(), WAIT_S)
        assert stats.refused == 4 and stats.received == 1 and len(stats.reasons) == 4
        assert any("not known to this version" in r for r in stats.reasons)
        assert any("too few parts" in r or "not of the form" in r for r in stats.reasons)
        (sample,) = got
        assert sample.attachment is None and sample.values["q"][0] > 0.99
    finally:
        await px4.close()
        await router.close()


async def test_put_on_a_closed_session_is_refused_and_close_is_idempotent():
    router, px4, _ = await _pair()
    pub = router.publisher("0/fmu/in/x/px4_msgs::msg::dds_::X_/RIHS01_" + "0" * 64)
    await px4.close()
    await router.close()
    await router.close()
    assert router.closed and not pub.put(b"\x00\x01\x00\x00")
    assert pub.stats.errors == 1
    with pytest.raises(ZenohSessionError, match="closed"):
        router.publisher("0/x")
    with pytest.raises(ZenohSessionError, match="closed"):
        router.watch_liveliness(lambda e: None)


async def test_open_errors_say_what_failed():
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    with pytest.raises(ZenohSessionError, match=f"could not connect to a router at {endpoint}"):
        await ZenohSession.open(ZenohSessionConfig("client", endpoint))
    router = await ZenohSession.open(ZenohSessionConfig("router", endpoint))
    try:
        with pytest.raises(ZenohSessionError, match=f"could not listen on {endpoint}"):
            await ZenohSession.open(ZenohSessionConfig("router", endpoint))
    finally:
        await router.close()


def test_config_is_validated_with_what_to_change():
    assert ZenohSessionConfig() == ZenohSessionConfig("router", "tcp/0.0.0.0:7447", False, 5.0)
    zenoh = pytest.importorskip("zenoh")
    cfg = ZenohSessionConfig().to_zenoh(zenoh)
    assert json.loads(cfg.get_json("mode")) == "router"
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    block = "transport/link/tx/queue/congestion_control/block/wait_before_close"
    assert json.loads(cfg.get_json(block)) == 5_000_000  # µs
    client = ZenohSessionConfig("client", "tcp/192.168.8.1:7447", block_limit_s=0.5).to_zenoh(zenoh)
    assert json.loads(client.get_json("connect/endpoints")) == ["tcp/192.168.8.1:7447"]
    assert json.loads(client.get_json(block)) == 500_000
    with pytest.raises(ValueError, match="block_limit_s"):
        ZenohSessionConfig(block_limit_s=0)
    for bad in ("0.0.0.0:7447", "tcp/0.0.0.0", "tcp/:7447", "tcp/0.0.0.0:0", "tcp/0.0.0.0:70000", "ws/h:1"):
        with pytest.raises(ValueError, match=r"e\.g\. tcp/0\.0\.0\.0:7447"):
            ZenohSessionConfig(endpoint=bad)
    with pytest.raises(ValueError, match="'router'"):
        ZenohSessionConfig(mode="peer")  # type: ignore[arg-type]


async def test_a_missing_zenoh_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "zenoh", None)  # what an environment without the extra gives `import zenoh`
    with pytest.raises(ZenohUnavailableError, match=r"pip install 'idapbc-offboard\[zenoh\]'"):
        await ZenohSession.open()


async def test_discover_times_out_with_the_fix_when_no_px4_comes():
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = await ZenohSession.open(ZenohSessionConfig("router", endpoint))
    try:
        found = await discover(router, INPUTS, OUTPUTS, timeout_s=0.3, endpoint=endpoint)
        assert not found.ok and found.waited_s >= 0.3
        (m,) = found.missing
        assert m.kind == "session" and f"client;{endpoint}" in m.fix
        with pytest.raises(ValueError, match="positive"):
            await discover(router, INPUTS, OUTPUTS, timeout_s=0)
    finally:
        await router.close()


def test_px4_like_tokens_built_here_are_the_recorded_ones():
    # what the emulator will declare: tokens built from parts, not copied strings
    for key in token_keys():
        tok = parse_token(key)
        if isinstance(tok, TopicToken):
            rebuilt = TopicToken(tok.domain, tok.zid, tok.node, tok.role, tok.topic, tok.type_name, tok.type_hash)
            assert rebuilt.key == key
