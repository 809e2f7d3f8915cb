"""Asyncio byte transports behind a connection URL: UDP in/out, TCP server/client, serial.

One interface for every kind::

    link = await open_link("udpin://0.0.0.0:14540", on_bytes)   # on_bytes(data: bytes, peer: Peer)
    link.send(frame)              # to every peer (udpin: every sender heard from; tcpin: every client)
    link.send(frame, peer)        # to one peer (the ``peer`` given to on_bytes)
    link.local_port               # bound port (udpin/tcpin with port 0; udpout/tcpout: the local ephemeral port)
    link.drain()                  # deliver now every chunk already waiting in the OS buffer (UDP, serial)
    link.set_receive_buffer(n)    # ask the OS for an n-byte receive buffer (UDP); the size granted, or None
    link.hold(); link.release()   # keep what arrives (in order) until released: see :meth:`Link.hold`
    link.close()

Everything runs on the caller's asyncio loop: receives are callbacks (datagram_received / data_received /
loop.add_reader on the serial fd), sends never block (a full TCP or serial buffer drops the chunk and counts it),
there are no threads and no polling sleeps. A peer is an opaque hashable: ``(host, port)`` for UDP, ``("tcp",
host, port)`` for a TCP connection, ``("serial", path)`` for the serial device.

``udpout`` keeps sending even when nobody listens yet (ICMP port-unreachable errors are counted and ignored), as
PX4 does towards 14540; ``tcpout`` reconnects every ``reconnect_s`` seconds while the server is away.

asyncio's datagram transport reads one datagram per event-loop iteration, so after the process was held up
(descheduled, a GC pause, a paused VM) a backlog is handed over one datagram per iteration while timers that
came due meanwhile run in between. :meth:`Link.drain` reads the whole backlog at once: a user that is about to
decide "nothing arrived" (a staleness deadline) or about to act on the newest sample calls it first. A UDP link
drains after every datagram the transport hands over, so a burst (an autopilot's telemetry of one tick) costs one
event-loop iteration, not one per datagram (each iteration is an epoll call and a handle: docs/cpu.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass

from offboard.link.urls import LinkUrl, parse_url

__all__ = ["Link", "LinkStats", "OnBytes", "Peer", "open_link"]

Peer = Hashable
OnBytes = Callable[[bytes, Peer], None]

MAX_UDP_PEERS = 16
TCP_WRITE_LIMIT = 512 * 1024  # bytes queued per connection before chunks are dropped
SERIAL_WRITE_LIMIT = 64 * 1024


@dataclass
class LinkStats:
    """Counters of one link (bytes and chunks are datagrams, TCP reads or serial reads)."""

    rx_bytes: int = 0
    rx_chunks: int = 0
    tx_bytes: int = 0
    tx_chunks: int = 0
    tx_dropped: int = 0
    errors: int = 0


class Link:
    """Base class of the transports; use :func:`open_link` to get one."""

    def __init__(self, url: LinkUrl, on_bytes: OnBytes) -> None:
        self.url = url
        self._on_bytes = on_bytes
        self.stats = LinkStats()
        self._closed = False
        self._held = False
        self._backlog: deque[tuple[bytes, Peer]] = deque()

    # --- interface -------------------------------------------------------------------------------------------
    def send(self, data: bytes, peer: Peer | None = None) -> None:
        """Queue ``data`` for every peer (``peer=None``) or one peer. Never blocks, never raises on I/O errors."""
        raise NotImplementedError

    def close(self) -> None:
        """Close the link; further sends are dropped silently."""
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

    def drain(self, limit: int = 4096) -> int:
        """Deliver, now, every chunk already waiting in the OS receive buffer (at most ``limit``), oldest first.

        Returns the number of chunks delivered. UDP and serial links read their buffer; TCP delivers every read
        at once already (one read takes up to 256 KiB), so it returns 0.
        """
        return 0

    def set_receive_buffer(self, nbytes: int) -> int | None:
        """Ask for an ``nbytes`` OS receive buffer (UDP only); returns the size granted [bytes], or None.

        Best effort: the OS caps the size (Linux: ``net.core.rmem_max``) and reports twice what it keeps for
        bookkeeping; an error leaves the buffer as it was and returns None.
        """
        return None

    def hold(self) -> None:
        """From now on keep what arrives, in order, instead of handing it over, until :meth:`release`.

        The user's reaction to one message then leaves before the next message is handed over, whatever the OS
        had already queued: the app settles its supervisor after a message that woke it, and a lockstep emulator
        keeps what a client sent after its answer for the next wait (docs/lockstep.md)."""
        self._held = True

    def release(self) -> int:
        """Hand over what arrived while held, oldest first, until there is none or a handler holds again;
        returns the number handed over."""
        self._held = False
        n = 0
        while self._backlog and not self._held and not self._closed:
            data, peer = self._backlog.popleft()
            self._on_bytes(data, peer)
            n += 1
        return n

    @property
    def held(self) -> bool:
        """True between :meth:`hold` and :meth:`release`."""
        return self._held

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound local (host, port), or None (serial)."""
        return None

    @property
    def local_port(self) -> int:
        addr = self.local_address
        return addr[1] if addr else 0

    @property
    def peers(self) -> list[Peer]:
        """Peers currently known (UDP senders heard from, TCP connections, the serial device)."""
        return []

    # --- helpers ---------------------------------------------------------------------------------------------
    def _deliver(self, data: bytes, peer: Peer) -> None:
        self.stats.rx_bytes += len(data)
        self.stats.rx_chunks += 1
        if self._held:
            self._backlog.append((data, peer))
            return
        self._on_bytes(data, peer)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url} local={self.local_address} peers={len(self.peers)}>"


# ------------------------------------------------------------------------------------------------------- UDP
class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: _UdpLink) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        owner = self.owner
        owner._received(data, (addr[0], addr[1]))
        owner.drain()  # the rest of the backlog now, not one datagram per event-loop iteration

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable and friends
        self.owner.stats.errors += 1


class _UdpLink(Link):
    """``udpin`` (bind, reply to every sender) or ``udpout`` (send to a fixed address, accept its replies)."""

    def __init__(self, url: LinkUrl, on_bytes: OnBytes) -> None:
        super().__init__(url, on_bytes)
        self._transport: asyncio.DatagramTransport | None = None
        self._peers: dict[tuple[str, int], None] = {}
        self._remote: tuple[str, int] | None = None
        self._drain_sock: socket.socket | None = None  # a dup of the transport's socket: same queue, own object

    async def _open(self, local_port: int) -> None:
        loop = asyncio.get_running_loop()
        if self.url.scheme == "udpin":
            tr, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), local_addr=(self.url.host, self.url.port)
            )
        else:
            infos = await loop.getaddrinfo(self.url.host, self.url.port, type=socket.SOCK_DGRAM)
            if not infos:
                raise OSError(f"cannot resolve {self.url.host!r} for {self.url}")
            family, _, _, _, sockaddr = infos[0]
            self._remote = (sockaddr[0], sockaddr[1])
            loopback = sockaddr[0].startswith("127.") or sockaddr[0] == "::1"
            bind_host = ("127.0.0.1" if family == socket.AF_INET else "::1") if loopback else (
                "0.0.0.0" if family == socket.AF_INET else "::"
            )
            sock = socket.socket(family, socket.SOCK_DGRAM)
            sock.setblocking(False)
            try:
                sock.bind((bind_host, local_port))
            except OSError:
                sock.close()
                raise
            tr, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self), sock=sock)
        self._transport = tr

    def _received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self._closed:
            return
        if self.url.scheme == "udpin":
            if addr in self._peers:
                # Move to the end: the most recent sender is the last to be evicted.
                del self._peers[addr]
            elif len(self._peers) >= MAX_UDP_PEERS:
                self._peers.pop(next(iter(self._peers)))
            self._peers[addr] = None
        elif self._remote is not None and addr != self._remote:
            self.stats.errors += 1  # a stray sender on an udpout socket: ignore it
            return
        self._deliver(data, addr)

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        tr = self._transport
        if self._closed or tr is None or tr.is_closing():
            return
        if self.url.scheme == "udpout":
            targets: list = [self._remote]
        elif peer is not None:
            targets = [peer]
        else:
            targets = list(self._peers)
        for addr in targets:
            try:
                tr.sendto(data, addr)
            except OSError:
                self.stats.errors += 1
                continue
            self.stats.tx_bytes += len(data)
            self.stats.tx_chunks += 1

    def _socket(self) -> socket.socket | None:
        """A plain socket on the transport's file descriptor (asyncio hands out only a restricted wrapper)."""
        tr = self._transport
        if self._closed or tr is None or tr.is_closing():
            return None
        if self._drain_sock is None:
            ts = tr.get_extra_info("socket")
            if ts is None:
                return None
            sock = socket.fromfd(ts.fileno(), ts.family, ts.type)
            sock.setblocking(False)
            self._drain_sock = sock
        return self._drain_sock

    def drain(self, limit: int = 4096) -> int:
        sock = self._socket()
        if sock is None:
            return 0
        n = 0
        while n < limit and not self._closed:
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable and friends, as the transport counts them
                self.stats.errors += 1
                break
            self._received(data, (addr[0], addr[1]))
            n += 1
        return n

    def set_receive_buffer(self, nbytes: int) -> int | None:
        sock = self._socket()
        if sock is None:
            return None
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(nbytes))
            return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
        except (OSError, ValueError, OverflowError):
            return None

    def close(self) -> None:
        super().close()
        if self._transport is not None:
            self._transport.close()
        if self._drain_sock is not None:
            self._drain_sock.close()
            self._drain_sock = None

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._transport is None:
            return None
        name = self._transport.get_extra_info("sockname")
        return (name[0], name[1]) if name else None

    @property
    def peers(self) -> list[Peer]:
        return [self._remote] if self.url.scheme == "udpout" else list(self._peers)


# ------------------------------------------------------------------------------------------------------- TCP
class _TcpConnection(asyncio.Protocol):
    def __init__(self, owner: _TcpLink) -> None:
        self.owner = owner
        self.transport: asyncio.Transport | None = None
        self.peer: Peer = ("tcp", "?", 0)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        name = transport.get_extra_info("peername") or ("?", 0)
        self.peer = ("tcp", name[0], name[1])
        with contextlib.suppress(OSError, AttributeError):
            transport.get_extra_info("socket").setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.owner._connections[self.peer] = self

    def data_received(self, data: bytes) -> None:
        if not self.owner.closed:
            self.owner._deliver(data, self.peer)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._connections.pop(self.peer, None)
        self.owner._lost()


class _TcpLink(Link):
    """``tcpin`` (a server, several clients) or ``tcpout`` (a client that reconnects)."""

    def __init__(self, url: LinkUrl, on_bytes: OnBytes, reconnect_s: float) -> None:
        super().__init__(url, on_bytes)
        self._server: asyncio.Server | None = None
        self._connections: dict[Peer, _TcpConnection] = {}
        self._reconnect_s = reconnect_s
        self._retry: asyncio.TimerHandle | None = None
        self._connecting: asyncio.Task | None = None
        self._client_sockname: tuple[str, int] | None = None

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.scheme == "tcpin":
            self._server = await loop.create_server(
                lambda: _TcpConnection(self), self.url.host, self.url.port, reuse_address=True
            )
        else:
            await self._connect()

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()
        tr, _ = await loop.create_connection(lambda: _TcpConnection(self), self.url.host, self.url.port)
        name = tr.get_extra_info("sockname")
        self._client_sockname = (name[0], name[1]) if name else None

    def _lost(self) -> None:
        if self.url.scheme == "tcpout" and not self._closed and not self._connections:
            self._schedule_reconnect()

    def _schedule_reconnect(self) -> None:
        if self._retry is None and not self._closed:
            loop = asyncio.get_running_loop()
            self._retry = loop.call_later(self._reconnect_s, self._reconnect)

    def _reconnect(self) -> None:
        self._retry = None
        if self._closed or self._connections:
            return

        async def attempt() -> None:
            try:
                await self._connect()
            except OSError:
                self.stats.errors += 1
                self._schedule_reconnect()

        self._connecting = asyncio.get_running_loop().create_task(attempt())

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        if self._closed:
            return
        conns = [self._connections[peer]] if peer is not None and peer in self._connections else (
            list(self._connections.values()) if peer is None else []
        )
        for c in conns:
            tr = c.transport
            if tr is None or tr.is_closing():
                continue
            if tr.get_write_buffer_size() > TCP_WRITE_LIMIT:
                self.stats.tx_dropped += 1
                continue
            tr.write(data)
            self.stats.tx_bytes += len(data)
            self.stats.tx_chunks += 1

    def close(self) -> None:
        super().close()
        if self._retry is not None:
            self._retry.cancel()
        if self._connecting is not None:
            self._connecting.cancel()
        for c in list(self._connections.values()):
            if c.transport is not None:
                c.transport.close()
        if self._server is not None:
            self._server.close()

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._server is not None and self._server.sockets:
            name = self._server.sockets[0].getsockname()
            return (name[0], name[1])
        return self._client_sockname

    @property
    def peers(self) -> list[Peer]:
        return list(self._connections)


# ---------------------------------------------------------------------------------------------------- serial
class _SerialLink(Link):
    """A serial device through pyserial's file descriptor and ``loop.add_reader`` / ``add_writer``."""

    def __init__(self, url: LinkUrl, on_bytes: OnBytes) -> None:
        super().__init__(url, on_bytes)
        self._serial = None
        self._fd = -1
        self._pending = bytearray()
        self._writer_on = False
        self._peer: Peer = ("serial", url.host)

    async def _open(self) -> None:
        import serial  # pyserial; imported here so that network-only users do not need it

        try:
            self._serial = serial.Serial(self.url.host, self.url.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open {self.url}: {exc}") from None
        self._fd = self._serial.fileno()
        os.set_blocking(self._fd, False)
        asyncio.get_running_loop().add_reader(self._fd, self._readable)

    def _readable(self) -> bool:
        """Read once and deliver; True if something was read."""
        if self._closed or self._fd < 0:
            return False
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return False
        except OSError:
            self.stats.errors += 1
            self.close()
            return False
        if data:
            self._deliver(data, self._peer)
        return bool(data)

    def drain(self, limit: int = 4096) -> int:
        n = 0
        while n < limit and self._readable():
            n += 1
        return n

    def _writable(self) -> None:
        self._flush()

    def _flush(self) -> None:
        loop = asyncio.get_running_loop()
        while self._pending:
            try:
                n = os.write(self._fd, self._pending)
            except BlockingIOError:
                break
            except OSError:
                self.stats.errors += 1
                self._pending.clear()
                break
            del self._pending[:n]
        if self._pending and not self._writer_on:
            loop.add_writer(self._fd, self._writable)
            self._writer_on = True
        elif not self._pending and self._writer_on:
            loop.remove_writer(self._fd)
            self._writer_on = False

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        if self._closed or self._fd < 0:
            return
        if len(self._pending) + len(data) > SERIAL_WRITE_LIMIT:
            self.stats.tx_dropped += 1
            return
        self._pending += data
        self.stats.tx_bytes += len(data)
        self.stats.tx_chunks += 1
        self._flush()

    def close(self) -> None:
        if self._closed:
            return
        super().close()
        if self._fd >= 0:
            loop = asyncio.get_running_loop()
            loop.remove_reader(self._fd)
            if self._writer_on:
                loop.remove_writer(self._fd)
        if self._serial is not None:
            self._serial.close()
        self._fd = -1

    @property
    def peers(self) -> list[Peer]:
        return [self._peer]


async def open_link(
    url: LinkUrl | str, on_bytes: OnBytes, *, local_port: int = 0, reconnect_s: float = 1.0
) -> Link:
    """Open the transport named by ``url`` on the running loop.

    Parameters
    ----------
    url : LinkUrl or str
        Connection URL (see :mod:`offboard.link.urls`).
    on_bytes : callable
        ``on_bytes(data, peer)`` for every chunk received, called from the loop.
    local_port : int
        Local port for ``udpout`` (0 = ephemeral).
    reconnect_s : float
        Retry period [s] of ``tcpout`` after its server went away.

    Raises
    ------
    ValueError
        Bad URL.
    OSError
        Cannot bind / connect / open (the message names the URL).
    """
    u = parse_url(url) if isinstance(url, str) else url
    try:
        if u.is_udp:
            link: Link = _UdpLink(u, on_bytes)
            await link._open(local_port)  # type: ignore[attr-defined]
        elif u.scheme in ("tcpin", "tcpout"):
            link = _TcpLink(u, on_bytes, reconnect_s)
            await link._open()  # type: ignore[attr-defined]
        else:
            link = _SerialLink(u, on_bytes)
            await link._open()  # type: ignore[attr-defined]
    except OSError as exc:
        raise OSError(exc.errno, f"cannot open {u}: {exc.strerror or exc}") from None
    return link
