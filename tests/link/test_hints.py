"""What the app says to check when nothing answers on its link (offboard/link/hints.py)."""

from __future__ import annotations

import pytest

from offboard.config.fly import LinkConfig
from offboard.link.hints import DEFAULT_URL, no_heartbeat_hint


def test_the_default_is_the_link_configs_default():
    assert LinkConfig().url == DEFAULT_URL


def test_the_default_url_says_connect_was_not_given():
    hint = no_heartbeat_hint(DEFAULT_URL)
    assert "No --connect was given" in hint and "14540" in hint
    assert "python -m sim --api udpout://HOST:14540" in hint  # the emulator that sends to it
    assert "--connect udpout://" in hint  # the other direction, for a vehicle that listens


@pytest.mark.parametrize(("url", "needles"), [
    ("udpin://127.0.0.1:14641", ["port 14641", "udpin:// listens", "--connect udpout://HOST:PORT"]),
    ("udpout://10.0.0.2:14540", ["listens on 10.0.0.2:14540", "--api udpin://10.0.0.2:14540",
                                 "--connect udpin://0.0.0.0:PORT"]),
    ("tcpout://127.0.0.1:5760", ["accepts TCP connections on 127.0.0.1:5760"]),
    ("serial:///dev/ttyAMA0:921600", ["/dev/ttyAMA0", "921600 bit/s", "SERIALx_PROTOCOL"]),
])
def test_each_kind_of_link_names_what_to_check(url, needles):
    hint = no_heartbeat_hint(url)
    for n in needles:
        assert n in hint, hint
    assert "No --connect was given" not in hint


def test_a_bad_url_is_named():
    assert "'udp://:14540'" in no_heartbeat_hint("udp://:14540")
