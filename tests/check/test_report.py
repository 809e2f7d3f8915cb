"""The check report: verdicts, readiness and exit code, the text and JSON forms."""

from __future__ import annotations

import json

import pytest

from offboard.check.report import FAIL, OK, WARN, CheckLine, CheckReport


def test_ready_until_a_line_fails():
    r = CheckReport()
    r.add(CheckLine("link", OK, "heartbeat"))
    r.add(None)  # a line that does not apply
    r.add(CheckLine("param X", WARN, "odd", "set X"))
    assert r.ready and r.exit_code == 0 and len(r.lines) == 2
    text = r.render()
    assert text.splitlines()[-1] == "READY, 1 warning"
    assert "fix: set X" in text
    r.add(CheckLine("rate ATTITUDE", FAIL, "short", "--rate 100"))
    assert not r.ready and r.exit_code == 2
    assert r.render().splitlines()[-1] == "NOT READY (1 FAIL: rate ATTITUDE), 1 warning"
    d = json.loads(json.dumps(r.as_dict()))
    assert d["ready"] is False and d["exit_code"] == 2 and [x["verdict"] for x in d["lines"]] == [OK, WARN, FAIL]
    assert r.line("param X").fix == "set X"
    with pytest.raises(KeyError, match="no check line"):
        r.line("nothing")


def test_an_ok_line_shows_no_fix_and_a_bad_verdict_is_refused():
    assert "fix" not in CheckLine("a", OK, "fine", "would be").render()
    with pytest.raises(ValueError, match="verdict"):
        CheckLine("a", "bad", "x")
