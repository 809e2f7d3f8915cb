"""MAVSDK-style connection URLs, shared by the emulator and the offboard app.

Accepted spellings (the same as MAVSDK 2.x / 4.x)::

    udpin://HOST:PORT       listen for UDP datagrams on HOST:PORT and reply to every peer heard from
    udpout://HOST:PORT      send UDP datagrams to HOST:PORT (from an ephemeral local port) and read replies
    tcpin://HOST:PORT       accept TCP connections on HOST:PORT (several clients at once)
    tcpout://HOST:PORT      connect to a TCP server at HOST:PORT
    serial:///dev/ttyX:BAUD a serial device at BAUD bit/s

PORT 0 means "any free port" for the listening kinds (udpin, tcpin); the bound port can then be read from the
open link. Old MAVSDK / MAVProxy spellings (``udp://:14540``, ``udp:127.0.0.1:14550``, ``tcp:host:port``,
``/dev/ttyUSB0``) are refused with a message that shows the right spelling.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

__all__ = ["SCHEMES", "LinkUrl", "parse_url"]

Scheme = Literal["udpin", "udpout", "tcpin", "tcpout", "serial"]
SCHEMES: tuple[str, ...] = ("udpin", "udpout", "tcpin", "tcpout", "serial")
_NET = ("udpin", "udpout", "tcpin", "tcpout")
_EXAMPLES = (
    "udpin://0.0.0.0:14540, udpout://127.0.0.1:14540, tcpin://0.0.0.0:5760, tcpout://127.0.0.1:5760, "
    "serial:///dev/ttyUSB0:57600"
)
_HOST_RE = re.compile(r"^[A-Za-z0-9.\-]+$|^\[[0-9A-Fa-f:.]+\]$")
_STANDARD_BAUDS = (
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
    1000000, 1500000, 2000000, 3000000,
)


@dataclass(frozen=True)
class LinkUrl:
    """A validated connection URL.

    Parameters
    ----------
    scheme : {"udpin", "udpout", "tcpin", "tcpout", "serial"}
        Kind of link.
    host : str
        IP address or host name (network kinds; IPv6 without brackets), or the device path (serial).
    port : int
        UDP / TCP port, 0..65535 (0 = any free port, only for ``udpin`` / ``tcpin``); 0 for serial.
    baud : int
        Serial bit rate [bit/s]; 0 for network kinds.
    """

    scheme: Scheme
    host: str
    port: int = 0
    baud: int = 0

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ValueError(f"unknown link scheme {self.scheme!r}; use one of: {_EXAMPLES}")
        if self.scheme == "serial":
            if not self.host.startswith("/") and not re.match(r"^COM\d+$", self.host):
                raise ValueError(
                    f"serial device must be an absolute path, e.g. serial:///dev/ttyUSB0:57600, got {self.host!r}"
                )
            if self.baud <= 0:
                raise ValueError(f"serial baud rate must be > 0, e.g. serial://{self.host}:57600")
        else:
            if not self.host:
                raise ValueError(f"{self.scheme}:// needs a host, e.g. {self.scheme}://127.0.0.1:14540")
            if not 0 <= self.port <= 65535:
                raise ValueError(f"port must be in 0..65535, got {self.port}")
            if self.port == 0 and self.scheme in ("udpout", "tcpout"):
                raise ValueError(f"{self.scheme}:// needs the remote port, e.g. {self.scheme}://{self.host}:14540")

    @property
    def is_server(self) -> bool:
        """True for the kinds that wait for peers (``udpin``, ``tcpin``)."""
        return self.scheme in ("udpin", "tcpin")

    @property
    def is_udp(self) -> bool:
        return self.scheme in ("udpin", "udpout")

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.host}:{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def _legacy_hint(text: str) -> str | None:
    """The right spelling for an old MAVSDK / MAVProxy URL, or None."""
    m = re.match(r"^udp://([^:/]*):(\d+)$", text)
    if m:
        host = m.group(1) or "0.0.0.0"
        out_host = m.group(1) or "127.0.0.1"
        return f"udpin://{host}:{m.group(2)} (listen) or udpout://{out_host}:{m.group(2)} (send)"
    m = re.match(r"^(udp|udpin|udpout|tcp|tcpin|tcpout):([^/].*):(\d+)$", text)
    if m:
        kind = {"udp": "udpin", "tcp": "tcpout"}.get(m.group(1), m.group(1))
        return f"{kind}://{m.group(2) or '0.0.0.0'}:{m.group(3)}"
    m = re.match(r"^tcp://([^:/]*):(\d+)$", text)
    if m:
        return f"tcpout://{m.group(1) or '127.0.0.1'}:{m.group(2)} (connect) or tcpin://0.0.0.0:{m.group(2)} (listen)"
    m = re.match(r"^(/dev/[^:,]+)[:,](\d+)$", text)
    if m:
        return f"serial://{m.group(1)}:{m.group(2)}"
    if text.startswith("/dev/"):
        return f"serial://{text}:57600"
    return None


def parse_url(text: str) -> LinkUrl:
    """Parse a connection URL (see the module docstring).

    Raises
    ------
    ValueError
        If ``text`` is not one of the accepted spellings; the message shows the right one.
    """
    if not isinstance(text, str):
        raise ValueError(f"a connection URL must be a string, got {type(text).__name__}")
    s = text.strip()
    m = re.match(r"^([a-z]+)://(.*)$", s)
    if not m or m.group(1) not in SCHEMES:
        hint = _legacy_hint(s)
        if hint:
            raise ValueError(f"connection URL {text!r} is not accepted; write {hint}")
        raise ValueError(f"connection URL {text!r} is not accepted; examples: {_EXAMPLES}")
    scheme, rest = m.group(1), m.group(2)
    if scheme == "serial":
        ms = re.match(r"^(.+):(\d+)$", rest)
        if not ms:
            raise ValueError(f"serial URL {text!r} needs a baud rate: serial://{rest or '/dev/ttyUSB0'}:57600")
        baud = int(ms.group(2))
        url = LinkUrl("serial", ms.group(1), 0, baud)
        return url
    mn = re.match(r"^\[([0-9A-Fa-f:.]+)\]:(\d+)$", rest) or re.match(r"^([^:\[\]/]*):(\d+)$", rest)
    if not mn:
        raise ValueError(
            f"connection URL {text!r} must be {scheme}://HOST:PORT, e.g. {scheme}://"
            f"{'0.0.0.0' if scheme in ('udpin', 'tcpin') else '127.0.0.1'}:14540"
        )
    host, port = mn.group(1), int(mn.group(2))
    if not host:
        default = "0.0.0.0" if scheme in ("udpin", "tcpin") else "127.0.0.1"
        raise ValueError(f"connection URL {text!r} has no host; write {scheme}://{default}:{port}")
    if not _HOST_RE.match(host) and ":" not in host:
        raise ValueError(f"connection URL {text!r}: {host!r} is not a valid host name or address")
    return LinkUrl(scheme, host, port)  # type: ignore[arg-type]


def standard_baud(baud: int) -> bool:
    """True if ``baud`` [bit/s] is a common serial rate (informational; any positive rate is accepted)."""
    return baud in _STANDARD_BAUDS
