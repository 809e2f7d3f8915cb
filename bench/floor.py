"""The floor of the app's CPU per control cycle in pure Python (docs/cpu.md, "The floor").

An ``asyncio.DatagramProtocol`` answers each ATTITUDE datagram, sent at the loop rate from a forked process on
loopback UDP, with one datagram back: either 20 bytes with nothing computed (``raw``: the event loop's wake,
``recvfrom`` and ``sendto`` alone) or pymavlink's ``parse_buffer`` of the ATTITUDE and its encode of a
SET_ATTITUDE_TARGET. Printed: the process's CPU time per answered datagram from the first to the last.

Usage: ``python -m bench.floor RATE_HZ SECONDS [raw]``. In ``make bench`` (bench/run.py calls :func:`main`):
``app_floor_us_per_cycle_250`` and ``_1000``, the pymavlink floor at each loop rate for :data:`BENCH_SECONDS`,
printed beside the app's figures (about 12 s in all).
"""

from __future__ import annotations

import asyncio
import os
import socket
import sys
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

BENCH_SECONDS = 4.0  # each rate's run in make bench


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


async def _run(rate: float, seconds: float, raw: bool) -> _Answer:
    """The answering protocol after ``seconds`` of ATTITUDE at ``rate`` [Hz] from a forked sender."""
    loop = asyncio.get_running_loop()
    tr, p = await loop.create_datagram_endpoint(lambda: _Answer(raw), local_addr=("127.0.0.1", 0))
    pid = os.fork()
    if pid == 0:
        _send(tr.get_extra_info("sockname")[1], rate, seconds)
        os._exit(0)
    await asyncio.sleep(seconds + 1.5)
    os.waitpid(pid, 0)
    tr.close()
    return p


def _us_per_cycle(p: _Answer) -> float:
    """Process CPU [µs] per answered datagram from the first to the last (nan with fewer than 2)."""
    return 1e6 * (p.cpu[1] - p.cpu[0]) / (p.n - 1) if p.n >= 2 else float("nan")


async def _main(rate: float, seconds: float, raw: bool) -> str:
    p = await _run(rate, seconds, raw)
    if p.n < 2:
        return f"rate {rate:g}: fewer than 2 datagrams answered"
    return (f"{'raw ' if raw else ''}rate {rate:g} Hz: {p.n} cycles, {_us_per_cycle(p):.1f} us CPU per cycle, "
            f"{(p.n - 1) / (p.wall[1] - p.wall[0]):.1f} Hz, load {os.getloadavg()[0]:.1f}")


def main(emit: Callable[[str, float, str], None], seconds: float = BENCH_SECONDS) -> None:
    """``app_floor_us_per_cycle_<rate>`` for 250 Hz and 1 kHz: the process CPU per cycle of an asyncio datagram
    wake, pymavlink's decode of an ATTITUDE, its encode of a SET_ATTITUDE_TARGET and one ``sendto``."""
    for rate in (250, 1000):
        emit(f"app_floor_us_per_cycle_{rate}", _us_per_cycle(asyncio.run(_run(float(rate), seconds, False))), "us")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: python -m bench.floor RATE_HZ SECONDS [raw]")
    print(asyncio.run(_main(float(sys.argv[1]), float(sys.argv[2]), len(sys.argv) > 3 and sys.argv[3] == "raw")))
