"""``offboard check``'s command line: a configuration offboard fly would refuse is a FAIL line (exit 2, nothing
opened), a bad --window is refused, and the command is registered in ``offboard``."""

from __future__ import annotations

import json

from offboard.cli import check, main


def test_an_invalid_configuration_is_a_fail_line_and_exit_2(capsys, tmp_path):
    code = check.main(["--rate", "5", "--json", "--log-dir", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert code == 2 and out["ready"] is False and out["exit_code"] == 2
    (line,) = out["lines"]
    assert line["name"] == "configuration" and line["verdict"] == "FAIL"
    assert "rate_hz must be in [20, 2000]" in line["text"]
    assert not list(tmp_path.iterdir())  # no link opened, no .tlog


def test_a_bad_window_is_refused(capsys):
    assert check.main(["--window", "0.2"]) == 2
    assert "--window must be in [1, 60] s" in capsys.readouterr().err


def test_registered_in_the_offboard_command(capsys):
    assert main.main(["--help"]) == 0
    assert "check:" in capsys.readouterr().out
