"""`offboard identify` in flight mode, with the flight replaced by its outcome: the exit codes and messages."""

from __future__ import annotations

import json

import pytest

from offboard.cli.main import main as cli
from offboard.identification import identify as ident
from tests.identification.test_identify import _write_tlog

FLY = ["identify", "--connect", "udpout://127.0.0.1:9", "--json"]


def _flight(monkeypatch, tmp_path, code: int, reason: str, tlog: bool = True) -> None:
    path = tmp_path / "flight.tlog"
    if tlog:
        _write_tlog(path)
    info = {"exit_code": code, "exit_reason": reason, "tlog": str(path), "csv": None, "autopilot": "px4",
            "vehicle": "config/vehicles/quad_x.toml"}
    monkeypatch.setattr(ident, "_run_flight", lambda ns: (code, info))


def test_complete_flight_is_fitted(monkeypatch, tmp_path, capsys):
    _flight(monkeypatch, tmp_path, 0, "task: complete")
    assert cli(FLY) == 0
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["flight"]["exit_reason"] == "task: complete" and doc["written"] is None
    assert doc["method"] == "whole record"
    assert "did not complete" not in out.err


@pytest.mark.parametrize(("code", "reason", "want"), [(3, "task: abort: refused: not in a steady hover", 2),
                                                       (3, "task: abort: tilt", 3), (4, "mode change", 4)])
def test_incomplete_flight_is_fitted_and_reported(monkeypatch, tmp_path, capsys, code, reason, want):
    _flight(monkeypatch, tmp_path, code, reason)
    assert cli(FLY) == want
    out = capsys.readouterr()
    assert json.loads(out.out)["flight"]["exit_reason"] == reason
    assert f"the flight did not complete ({reason}): nothing written" in out.err


@pytest.mark.parametrize(("code", "want"), [(0, 1), (3, 3)])
def test_flight_without_a_record(monkeypatch, tmp_path, capsys, code, want):
    _flight(monkeypatch, tmp_path, code, "error: link lost", tlog=False)
    assert cli(FLY) == want
    out = capsys.readouterr()
    assert out.out == "" and "the flight left no record (error: link lost)" in out.err


def test_unreadable_record_gives_the_flight_code(monkeypatch, tmp_path, capsys):
    _flight(monkeypatch, tmp_path, 3, "task: abort: tilt", tlog=False)
    (tmp_path / "flight.tlog").write_bytes(b"")
    assert cli(FLY) == 3
    assert capsys.readouterr().err.startswith("offboard identify: ")
