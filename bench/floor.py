"""The floor of the app's CPU per control cycle in pure Python (docs/cpu.md, "The floor").

An ``asyncio.DatagramProtocol`` answers each ATTITUDE datagram, sent at the loop rate from a forked process on
loopback UDP, with one datagram back: either 20 bytes with nothing computed (``raw``: the event loop's wake,
``recvfrom`` and ``sendto`` alone) or pymavlink's ``parse_buffer`` of the ATTITUDE and its encode of a
SET_ATTITUDE_TARGET. Printed: the process's CPU time per answered datagram from the first to the last.

Usage: ``python -m bench.floor RATE_HZ SECONDS [raw]``.
"""

from __future__ import annotations

import asyncio
import os
import socket
import sys
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink


def _send(port: int, rate: float, seconds: float) -> None:
    """ATTITUDE at ``rate`` [Hz] to 127.0.0.1:``port`` for ``seconds`` (+1 s), paced on the monotonic clock."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    k = 0
    while True:
        k += 1
        now = time.monotonic()
        if now < t0 + k / rate:
            time.sleep(t0 + k / rate - now)
        if now - t0 > seconds + 1.0:
            break
        msg = mavlink.MAVLink_attitude_message(int(k * 1000 / rate), 0.01, 0.02, 0.3, 0.001, 0.002, 0.003)
        s.sendto(msg.pack(mav), ("127.0.0.1", port))


class _Answer(asyncio.DatagramProtocol):
    def __init__(self, raw: bool) -> None:
        self.raw = raw
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.mav.robust_parsing = True
        self.n = 0
        self.cpu = (0.0, 0.0)
        self.wall = (0.0, 0.0)
        self.tr: Any = None

    def connection_made(self, transport: Any) -> None:
        self.tr = transport

    def _count(self) -> None:
        cpu, wall = time.process_time(), time.monotonic()
        self.n += 1
        self.cpu = (cpu if self.n == 1 else self.cpu[0], cpu)
        self.wall = (wall if self.n == 1 else self.wall[0], wall)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        if self.raw:
            self.tr.sendto(data[:20], addr)
            self._count()
            return
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() == "ATTITUDE":
                out = self.mav.set_attitude_target_encode(msg.time_boot_ms, 1, 1, 128, [1.0, 0.0, 0.0, 0.0],
                                                          msg.rollspeed, 0.0, 0.0, 0.5)
                self.tr.sendto(out.pack(self.mav), addr)
                self._count()


async def _main(rate: float, seconds: float, raw: bool) -> str:
    loop = asyncio.get_running_loop()
    tr, p = await loop.create_datagram_endpoint(lambda: _Answer(raw), local_addr=("127.0.0.1", 0))
    pid = os.fork()
    if pid == 0:
        _send(tr.get_extra_info("sockname")[1], rate, seconds)
        os._exit(0)
    await asyncio.sleep(seconds + 2.0)
    os.waitpid(pid, 0)
    tr.close()
    if p.n < 2:
        return f"rate {rate:g}: fewer than 2 datagrams answered"
    return (f"{'raw ' if raw else ''}rate {rate:g} Hz: {p.n} cycles, "
            f"{1e6 * (p.cpu[1] - p.cpu[0]) / (p.n - 1):.1f} us CPU per cycle, "
            f"{(p.n - 1) / (p.wall[1] - p.wall[0]):.1f} Hz, load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: python -m bench.floor RATE_HZ SECONDS [raw]")
    print(asyncio.run(_main(float(sys.argv[1]), float(sys.argv[2]), len(sys.argv) > 3 and sys.argv[3] == "raw")))
