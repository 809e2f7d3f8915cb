"""``offboard fly`` as a new user meets it, the real command in process: nothing answering on the link."""

from __future__ import annotations

import json
import socket

import pytest

from offboard.cli import fly
from offboard.vehicle import mavlink_backend


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("scheme", ["udpin", "udpout"])
def test_no_heartbeat_is_a_link_error_that_says_what_to_check_and_leaves_no_logs(tmp_path, capsys, monkeypatch,
                                                                                 scheme):
    """A port nothing sends to (udpin) or listens on (udpout): exit 1 (the link error of the README), one line
    saying what to check, no CSV and no .tlog left in the log directory; the summary says why."""
    monkeypatch.setattr(mavlink_backend, "CONNECT_TIMEOUT_S", 0.5)  # 15 s of local time in flight
    port = _free_udp_port()
    logs = tmp_path / "logs"
    summary = tmp_path / "summary.json"
    code = fly.main(["--connect", f"{scheme}://127.0.0.1:{port}", "--task", "hover", "--arm", "--log-dir", str(logs),
                     "--no-status", "--summary-json", str(summary)])
    err = capsys.readouterr().err
    assert code == 1, err
    lines = [ln for ln in err.splitlines() if ln.startswith("offboard: ")]
    assert len(lines) == 3, err  # where it listens, the reason (once), the result
    assert lines.pop(0) == f"offboard: waiting for the autopilot's heartbeat on {scheme}://127.0.0.1:{port}"
    assert lines[0].startswith(f"offboard: exit: link error: no autopilot heartbeat on {scheme}://127.0.0.1:{port}")
    assert "Check that the autopilot or the emulator runs" in lines[0]
    assert ("--connect udpout://" if scheme == "udpin" else "--connect udpin://") in lines[0]  # the other direction
    assert lines[1] == f"offboard: result: error (exit code 1); no control step; summary {summary}"
    assert not list(logs.glob("*.csv")) and not list(logs.glob("*.tlog"))
    doc = json.loads(summary.read_text())
    assert doc["exit_reason"].startswith("link error: no autopilot heartbeat") and doc["tlog"] is None
    assert "csv" not in doc


def test_the_default_url_is_named_when_connect_is_forgotten(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(mavlink_backend, "CONNECT_TIMEOUT_S", 0.3)
    try:
        code = fly.main(["--task", "hover", "--log-dir", str(tmp_path), "--no-status"])
    except OSError as exc:  # port 14540 taken on this machine (a SITL or another test): not this test's subject
        pytest.skip(f"udpin://0.0.0.0:14540 cannot be opened here: {exc}")
    err = capsys.readouterr().err
    if "Address already in use" in err:
        pytest.skip("udpin://0.0.0.0:14540 is in use on this machine")
    assert code == 1, err
    assert "No --connect was given: udpin://0.0.0.0:14540 is the default." in err
    assert ("offboard: waiting for the autopilot's heartbeat on udpin://0.0.0.0:14540 (no --connect given: the "
            "default, PX4 SITL's offboard port)") in err  # said at once, not after the wait
