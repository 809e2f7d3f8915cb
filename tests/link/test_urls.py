"""Connection URLs: the accepted spellings parse; the others are refused with the right spelling."""

import pytest

from offboard.link.urls import LinkUrl, parse_url


@pytest.mark.parametrize(
    ("text", "scheme", "host", "port", "baud"),
    [
        ("udpin://0.0.0.0:14540", "udpin", "0.0.0.0", 14540, 0),
        ("udpout://127.0.0.1:14550", "udpout", "127.0.0.1", 14550, 0),
        ("tcpin://127.0.0.1:0", "tcpin", "127.0.0.1", 0, 0),
        ("tcpout://localhost:5760", "tcpout", "localhost", 5760, 0),
        ("udpin://[::1]:14540", "udpin", "::1", 14540, 0),
        ("serial:///dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0", 0, 57600),
        ("  udpin://127.0.0.1:0 ", "udpin", "127.0.0.1", 0, 0),
    ],
)
def test_good_urls_parse(text: str, scheme: str, host: str, port: int, baud: int) -> None:
    u = parse_url(text)
    assert (u.scheme, u.host, u.port, u.baud) == (scheme, host, port, baud)
    assert parse_url(str(u)) == u  # canonical form round-trips


@pytest.mark.parametrize(
    ("text", "hint"),
    [
        ("udp://:14540", "udpin://0.0.0.0:14540"),
        ("udp://127.0.0.1:14550", "udpin://127.0.0.1:14550"),
        ("udp:127.0.0.1:14550", "udpin://127.0.0.1:14550"),
        ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("tcp://127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("/dev/ttyACM0:115200", "serial:///dev/ttyACM0:115200"),
        ("/dev/ttyACM0", "serial:///dev/ttyACM0:57600"),
        ("serial:///dev/ttyUSB0", "serial:///dev/ttyUSB0:57600"),
        ("udpin://:14540", "udpin://0.0.0.0:14540"),
        ("udpout://127.0.0.1", "udpout://HOST:PORT"),
        ("http://x:1", "udpin://0.0.0.0:14540"),
    ],
)
def test_bad_urls_show_the_right_spelling(text: str, hint: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_url(text)
    assert hint in str(err.value)


@pytest.mark.parametrize("text", ["udpin://127.0.0.1:70000", "udpout://127.0.0.1:0", "tcpout://h_st:1", "serial://tty:9600"])
def test_out_of_range_or_malformed(text: str) -> None:
    with pytest.raises(ValueError):
        parse_url(text)


def test_non_string_refused() -> None:
    with pytest.raises(ValueError):
        parse_url(14540)  # type: ignore[arg-type]


def test_dataclass_validates_at_construction() -> None:
    with pytest.raises(ValueError, match="scheme"):
        LinkUrl("udp", "127.0.0.1", 1)  # type: ignore[arg-type]
    assert LinkUrl("tcpin", "127.0.0.1", 0).is_server
    assert not LinkUrl("udpout", "127.0.0.1", 5).is_server
