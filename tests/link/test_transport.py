"""Transports on loopback: UDP in/out with several peers, TCP server/client, serial through a pty."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from offboard.link.transport import Link, open_link


class Inbox:
    """Collects (data, peer) and lets a test await the n-th chunk without sleeping."""

    def __init__(self) -> None:
        self.items: list[tuple[bytes, object]] = []
        self._event = asyncio.Event()

    def __call__(self, data: bytes, peer: object) -> None:
        self.items.append((data, peer))
        self._event.set()

    async def wait(self, n: int, timeout: float = 5.0) -> None:
        async def loop() -> None:
            while len(self.items) < n:
                self._event.clear()
                await self._event.wait()

        await asyncio.wait_for(loop(), timeout)

    @property
    def data(self) -> bytes:
        return b"".join(d for d, _ in self.items)


async def test_udpin_replies_to_every_sender() -> None:
    server_in = Inbox()
    server = await open_link("udpin://127.0.0.1:0", server_in)
    port = server.local_port
    assert port > 0
    a_in, b_in = Inbox(), Inbox()
    a = await open_link(f"udpout://127.0.0.1:{port}", a_in)
    b = await open_link(f"udpout://127.0.0.1:{port}", b_in)
    try:
        a.send(b"hello-a")
        b.send(b"hello-b")
        await server_in.wait(2)
        assert {d for d, _ in server_in.items} == {b"hello-a", b"hello-b"}
        assert len(server.peers) == 2
        server.send(b"to-all")
        await a_in.wait(1)
        await b_in.wait(1)
        assert a_in.items[0][0] == b"to-all" and b_in.items[0][0] == b"to-all"
        # reply to one peer only
        server.send(b"only-a", server_in.items[0][1] if server_in.items[0][0] == b"hello-a" else server_in.items[1][1])
        await a_in.wait(2)
        assert a_in.items[1][0] == b"only-a"
        assert server.stats.rx_chunks == 2 and server.stats.tx_chunks == 3
    finally:
        for link in (server, a, b):
            link.close()


async def test_udpout_tolerates_nobody_listening() -> None:
    # Find a port nobody listens on (bind then close).
    probe = await open_link("udpin://127.0.0.1:0", lambda d, p: None)
    port = probe.local_port
    probe.close()
    out = await open_link(f"udpout://127.0.0.1:{port}", lambda d, p: None)
    try:
        for _ in range(5):
            out.send(b"x")
            await asyncio.sleep(0)  # let ICMP errors arrive (not a readiness wait)
        assert out.stats.tx_chunks == 5
    finally:
        out.close()
    out.send(b"after close")  # silently dropped
    assert out.closed


async def test_tcp_server_with_two_clients_and_client_reconnect() -> None:
    srv_in = Inbox()
    srv = await open_link("tcpin://127.0.0.1:0", srv_in)
    port = srv.local_port
    c1_in, c2_in = Inbox(), Inbox()
    c1 = await open_link(f"tcpout://127.0.0.1:{port}", c1_in)
    c2 = await open_link(f"tcpout://127.0.0.1:{port}", c2_in)
    try:
        c1.send(b"one")
        c2.send(b"two")
        await srv_in.wait(2)
        assert sorted(d for d, _ in srv_in.items) == [b"one", b"two"]
        assert len(srv.peers) == 2
        srv.send(b"both")
        await c1_in.wait(1)
        await c2_in.wait(1)
        assert c1_in.data == b"both" and c2_in.data == b"both"
        assert c1.local_port > 0
    finally:
        for link in (c1, c2, srv):
            link.close()


async def test_tcpout_refused_is_a_clear_oserror() -> None:
    probe = await open_link("tcpin://127.0.0.1:0", lambda d, p: None)
    port = probe.local_port
    probe.close()
    await asyncio.sleep(0)
    with pytest.raises(OSError, match=f"tcpout://127.0.0.1:{port}"):
        await open_link(f"tcpout://127.0.0.1:{port}", lambda d, p: None)


async def test_bind_conflict_is_a_clear_oserror() -> None:
    a = await open_link("tcpin://127.0.0.1:0", lambda d, p: None)
    try:
        with pytest.raises(OSError, match="cannot open tcpin"):
            await open_link(f"tcpin://127.0.0.1:{a.local_port}", lambda d, p: None)
    finally:
        a.close()


async def test_serial_through_a_pty() -> None:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    inbox = Inbox()
    link: Link = await open_link(f"serial://{path}:57600", inbox)
    loop = asyncio.get_running_loop()
    got = bytearray()
    ev = asyncio.Event()

    def readable() -> None:
        got.extend(os.read(master, 4096))
        ev.set()

    loop.add_reader(master, readable)
    try:
        os.write(master, b"from-device")
        await inbox.wait(1)
        assert inbox.data.startswith(b"from")
        link.send(b"to-device")
        while b"to-device" not in got:
            ev.clear()
            await asyncio.wait_for(ev.wait(), 5)
        assert link.peers == [("serial", path)]
    finally:
        loop.remove_reader(master)
        link.close()
        os.close(master)
        os.close(slave)


async def test_serial_missing_device() -> None:
    with pytest.raises(OSError, match="serial:///dev/does-not-exist"):
        await open_link("serial:///dev/does-not-exist:57600", lambda d, p: None)


async def test_udp_drain_reads_the_whole_backlog_at_once_in_order() -> None:
    """A backlog that built up while the loop was held up is delivered by one drain() call, oldest first."""
    inbox = Inbox()
    server = await open_link("udpin://127.0.0.1:0", inbox)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        n = 200  # within the default receive buffer (Linux keeps ~256 small datagrams in 208 KiB)
        for i in range(n):  # sent without yielding to the loop: the transport cannot have read any
            sender.sendto(b"m%03d" % i, ("127.0.0.1", server.local_port))
        assert inbox.items == []
        assert server.drain() == n
        assert [d for d, _ in inbox.items] == [b"m%03d" % i for i in range(n)]
        assert server.peers == [inbox.items[0][1]]  # the sender became a peer, as for a normal read
        assert server.stats.rx_chunks == n
        assert server.drain() == 0  # nothing left; the transport's own read finds nothing either
        await asyncio.sleep(0)
        assert len(inbox.items) == n
        sender.sendto(b"after", ("127.0.0.1", server.local_port))
        await inbox.wait(n + 1)  # the transport still reads normally afterwards
        assert inbox.items[-1][0] == b"after"
        assert server.drain(limit=5) == 0
    finally:
        sender.close()
        server.close()
    assert server.drain() == 0  # closed: nothing, no error


async def test_udp_hands_a_burst_over_at_its_first_datagram() -> None:
    """The transport's read of one datagram drains the rest of the burst with it: one event-loop iteration for the
    whole burst, in order, not one iteration per datagram."""
    inbox = Inbox()
    server = await open_link("udpin://127.0.0.1:0", inbox)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    iterations = 0

    def count() -> None:  # a callback that re-schedules itself: it runs once per event-loop iteration
        nonlocal iterations
        iterations += 1
        if len(inbox.items) < 5:
            asyncio.get_running_loop().call_soon(count)

    try:
        for i in range(5):
            sender.sendto(b"b%d" % i, ("127.0.0.1", server.local_port))
        asyncio.get_running_loop().call_soon(count)
        await inbox.wait(5)
        assert [d for d, _ in inbox.items] == [b"b%d" % i for i in range(5)]
        assert iterations <= 3  # the whole burst arrived in one read (its first datagram), whatever the batching
    finally:
        sender.close()
        server.close()


async def test_udp_receive_buffer_is_granted_and_others_say_none() -> None:
    udp = await open_link("udpin://127.0.0.1:0", lambda d, p: None)
    tcp = await open_link("tcpin://127.0.0.1:0", lambda d, p: None)
    try:
        got = udp.set_receive_buffer(1 << 16)
        assert got is not None and got >= 1 << 16  # Linux reports twice what it keeps for bookkeeping
        assert tcp.set_receive_buffer(1 << 16) is None
        assert tcp.drain() == 0
    finally:
        udp.close()
        tcp.close()


async def test_serial_drain_reads_what_waits_on_the_device() -> None:
    """Written to the pty's device side without a loop iteration, then drained at once (the serial backlog)."""
    master, slave = os.openpty()
    inbox = Inbox()
    link: Link = await open_link(f"serial://{os.ttyname(slave)}:57600", inbox)
    try:
        os.write(master, b"x" * 3000)
        assert link.drain() >= 1 and inbox.data == b"x" * 3000
        assert link.drain() == 0
    finally:
        link.close()
        os.close(master)
        os.close(slave)
