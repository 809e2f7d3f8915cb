"""The first minutes of a new user, against the real emulator (issue 23): what ``offboard fly`` says at the end of a
flight, a task with nothing to do refused before arming, and the emulator's terminal saying what the vehicle did.

Flights in lockstep (tests/e2e/harness.py): the app in its own process, as on a companion computer.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.e2e.harness import Truth, fly_subprocess, start_vehicle

pytestmark = pytest.mark.e2e


def _said(err: str) -> list[str]:
    """The app's own lines (``offboard: ...``), without the prefix."""
    return [ln[len("offboard: "):] for ln in err.splitlines() if ln.startswith("offboard: ")]


async def test_a_hover_ends_with_exit_then_the_hand_back_then_one_result_line(tmp_path):
    async with start_vehicle() as emu:
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, "--task", "hover", "--arm",
                                                   "--altitude", "1.5", "--duration", "1"], tmp_path)
        emulator_lines = [ln.split(" s: ", 1)[1].strip() for ln in emu.stderr if re.match(r"emulator: t=", ln)]
    assert code == 0, err[-2000:]
    said = _said(err)
    assert said.count("exit: duration 1 s reached") == 1
    i_exit = said.index("exit: duration 1 s reached")
    assert said[i_exit + 1] == "vehicle in AUTO.LOITER"  # how it was left comes after why
    result = said[-1]
    assert said[i_exit + 2:] == [result] and sum(s.startswith("result:") for s in said) == 1
    assert result.startswith("result: ok (exit code 0); position error ")
    m = re.search(r"position error ([0-9.]+) m max / ([0-9.]+) m rms", result)
    assert m and float(m.group(1)) == pytest.approx(summary["position_error_max_m"], abs=0.006)
    assert float(m.group(1)) < 1.0  # the realistic PX4-like estimate holds within 1 m (README)
    assert f"{summary['control_steps']} control steps, {summary['missed_cycles']} missed cycles" in result
    with Path(summary["csv"]).open() as fh:
        assert summary["control_steps"] == sum(1 for _ in fh) - 1 > 0  # one CSV row per control step
    pytest.importorskip("matplotlib")
    from offboard.records.plot import build_figure, read_flight_csv

    title = build_figure(read_flight_csv(summary["csv"])).get_suptitle()  # offboard plot counts them alike
    assert f", {summary['control_steps']} control steps" in title, title
    for path in (summary["csv"], summary["tlog"], str(tmp_path / "summary.json")):
        assert path in result and Path(path).is_file()
    # the emulator's terminal: the client, the mode it entered, arming, take-off and the hand back
    assert any(ln.startswith("client system 1 component 191 heard on the api link") for ln in emulator_lines)
    for event in ("mode AUTO.LOITER -> OFFBOARD", "armed", "took off", "mode OFFBOARD -> AUTO.LOITER"):
        assert emulator_lines.count(event) == 1, (event, emulator_lines)
    assert emulator_lines.index("armed") < emulator_lines.index("took off") < \
        emulator_lines.index("mode OFFBOARD -> AUTO.LOITER")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_land_on_the_ground_is_refused_before_arming(tmp_path, autopilot):
    extra = ["--set-guid-options"] if autopilot == "ardupilot" else []
    async with start_vehicle("--autopilot", autopilot) as emu:
        truth = await Truth.open(emu.truth_url)
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, "--task", "land", "--arm", *extra],
                                                  tmp_path)
        await truth.until_time(truth.samples[-1].t + 0.5)  # what the vehicle did until after the app left
        truth.close()
    assert code == 2, err[-2000:]
    said = _said(err)
    refusals = [s for s in said if "nothing to land" in s]
    assert len(refusals) == 1 and refusals[0].startswith("exit: refused: --task land: the vehicle is already on "
                                                         "the ground"), said
    assert said[-1].startswith("result: refused (exit code 2); no control step")
    assert not any(s.startswith(("arming", "entering")) for s in said)
    assert truth.samples and not any(s.armed for s in truth.samples)  # never armed
    assert all(s.landed for s in truth.samples)
    assert summary["setpoints_sent"] == 0
