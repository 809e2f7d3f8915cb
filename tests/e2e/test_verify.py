"""``offboard verify`` end to end: one lockstep flight against the ideal emulator, its report, and the same report
from the CSV; a recorded flight without steps refused. The 5-seed realistic acceptance is bench/verify.py's."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from offboard.cli.verify import main as verify_main
from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, ROOT, Truth, lockstep_app_args, start_vehicle
from tests.prefork import spawn_module

pytestmark = pytest.mark.e2e

DESIRED = ("--desired-inertia", "1,1,1", "--stiffness", "16,16,4", "--damping-rot", "8,8,4", "--desired-mass", "1",
           "--damping-thrust", "2")
SHORT = ("--repeats", "1", "--thrust-pairs", "2")
TOLERANCE = ("--tolerance", "0.15")  # yaw as flown is 10 % light at N = I (the loop's 24 ms: N − K̄_R τ)


async def test_ideal_flight_verifies_the_desired_body(tmp_path):
    """N = I, m_d = 1 kg on the ideal world (rates, 250 Hz, lockstep): every ratio within 2.5 % (yaw with the
    vehicle file's rate-loop gain, 0.932: the measured actuation gain then about 1), the loop's measured dead time +
    lag near the rotors' 20 ms, the body as flown in yaw N − K̄_R τ (the loop's delay τ left in it: about 0.90), and
    the verdict 0 at a 15 % tolerance (as flown counts too); the rate-loop gains to write are the file's;
    the fit on the emulator's truth, read with the record's own latency, gives the same figures within 0.01 (the
    ideal estimate is the truth, late); ``--from-csv`` on the flight's CSV repeats the report exactly. The flight
    flies a copy of the vehicle file with ``--write-rate-gains``: only its gains line changes, to what was offered."""
    vehicle = tmp_path / "vehicle.toml"
    shutil.copy(ROOT / IDEAL_VEHICLE[1], vehicle)
    async with start_vehicle(*IDEAL, "--truth-rate", "250") as emu:
        truth = await Truth.open(emu.truth_url)
        argv = lockstep_app_args(["--connect", emu.api_url, "--vehicle", str(vehicle), *DESIRED, *SHORT, *TOLERANCE,
                                  "--write-rate-gains"])
        proc = await spawn_module("offboard.cli", ["verify", *argv, "--arm", "--log-dir", str(tmp_path),
                                                   "--no-status", "--json"], cwd=ROOT)
        out, err = await proc.communicate()
        truth.close()
    assert proc.returncode == 0, err.decode()[-3000:]
    report = json.loads(out)
    ratios = {q["name"]: q["ratio"] for q in report["quantities"]}
    print(ratios)
    assert set(ratios) == {f"{k}_{a}" for k in ("N", "K_R") for a in ("roll", "pitch", "yaw")} | {"m_d", "m_thrust"}
    for name, r in ratios.items():
        assert abs(r - 1.0) < 0.025, (name, r)
    assert {a: report["loop"][a]["dead_time_s"] + report["loop"][a]["lag_s"] for a in ("roll", "pitch")} == \
        pytest.approx({"roll": 0.018, "pitch": 0.018}, abs=0.01)  # the rotors' 20 ms lag inside the rate loop
    for q in report["quantities"]:  # an interval around its estimate
        assert q["interval"][0] <= q["achieved"] <= q["interval"][1]
    # the yaw rate loop realises 0.932 of J/T_r (quad_x_ideal.toml's gains_px4): asked with it, what is asked
    yaw = report["loop"]["yaw"]
    assert 0.97 < yaw["actuation_gain"] < 1.03 and yaw["law_ratio"]["N_yaw"] == pytest.approx(1.0, abs=0.025)
    gains = report["rate_loop_gains"]
    assert gains["problem"] is None and gains["key"] == "gains_px4" and gains["in_effect"] == [1.0, 1.0, 0.932]
    assert gains["calibrated"] == pytest.approx([1.0, 1.0, 0.932], abs=0.03)
    assert gains["written"] == str(vehicle)  # the copy, its one line rewritten in place
    before, after = (ROOT / IDEAL_VEHICLE[1]).read_text().splitlines(), vehicle.read_text().splitlines()
    changed = [b for a, b in zip(before, after, strict=True) if a != b]
    assert changed == ["gains_px4 = [" + ", ".join(f"{x:.3f}" for x in gains["calibrated"]) + "]"]
    # as flown, the delay τ of the law's loop is left in the body: N − K̄_R τ at this slow axis (K̄_R/N = 4 1/s)
    assert yaw["as_flown"]["N_yaw"] == pytest.approx(1.0 - 4.0 * yaw["delay_s"], abs=0.02)

    # the truth of the emulator, fitted the same way
    from offboard.cli.verify import _config, _parser
    from offboard.verification.analysis import VerifyRules, verify
    from offboard.verification.fit import ThrustPlant
    from offboard.verification.record import load_csv, truth_latency, with_truth

    record = load_csv(report["csv"])
    t = np.array([s.t for s in truth.samples])
    eul = np.array([Truth.euler(s) for s in truth.samples])
    vel = np.array([s.velocity for s in truth.samples])
    cfg = _config(_parser().parse_args([*IDEAL_VEHICLE, *DESIRED]))
    af = cfg.airframe
    latency = truth_latency(record, t, eul, vel)  # the ideal estimate reports the state 1.5 ms after the truth
    assert 0.0 <= latency[0] < 0.005
    v = verify(with_truth(record, t, eul, vel, latency), cfg.desired, af.mass,
               ThrustPlant(af.drag[2] / af.mass, af.motor_time_constant, af.gravity), VerifyRules(tolerance=0.15))
    assert v.exit_code == 0, v.problems
    for q in v.quantities:
        assert q.ratio == pytest.approx(ratios[q.name], abs=0.01), q.name

    # the same record, verified from its CSV
    again = tmp_path / "again"
    code = verify_main(["--from-csv", report["csv"], *IDEAL_VEHICLE, *DESIRED, *TOLERANCE, "--json", "--out",
                        str(again)])
    assert code == 0
    doc = json.loads((again / (report["csv"].rsplit("/", 1)[-1].removesuffix(".csv") + "-verify.json")).read_text())
    assert doc["quantities"] == report["quantities"]
    assert math.isfinite(doc["fits"]["thrust"]["a_per_s"])
    assert doc["rate_loop_gains"] is None  # a CSV does not say its output: no gains without --output rates
    code = verify_main(["--from-csv", report["csv"], *IDEAL_VEHICLE, *DESIRED, *TOLERANCE, "--output", "rates",
                        "--autopilot", "px4", "--json", "--out", str(again)])
    assert code == 0
    doc = json.loads((again / (report["csv"].rsplit("/", 1)[-1].removesuffix(".csv") + "-verify.json")).read_text())
    flown = {k: v for k, v in report["rate_loop_gains"].items() if k != "written"}
    assert doc["rate_loop_gains"] == flown  # the same gains, the same file entry (nothing written from a CSV)


def test_a_flight_without_steps_is_refused(capsys):
    """The recorded ArduPilot SITL identification flight (tests/data/sitl) has rate steps but no verify windows:
    exit 2, naming what is missing."""
    code = verify_main(["--from-csv", str(ROOT / "tests/data/sitl/ardupilot-identify.csv.gz"), "--out",
                        "/dev/null/none"])
    assert code == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "no step windows" in text and "verify_<roll|pitch|yaw|thrust>_<k>" in text


@pytest.mark.wall_time("mavsdk_server resends setpoints at 20 Hz of wall time: no lockstep")
async def test_verify_flies_on_the_mavsdk_backend(tmp_path):
    """``offboard verify --backend mavsdk`` on the ideal PX4 in real time, roll only (4 windows, no thrust pairs):
    N̂ and K̂_R within 2.5 %, verdict 0, the loop measured on roll; the rate-loop gains not offered (pitch and yaw
    not flown). MAVSDK drops telemetry while its callback thread is stalled, and a loaded CI machine stalled it past
    the 50 ms ATTITUDE limit in one make test: the link's silence is allowed 0.25 s here (the staleness failsafe
    itself is tests/e2e/test_mavsdk.py's subject)."""
    pytest.importorskip("mavsdk", reason="MAVSDK-Python 4.x not installed (pip install '.[mavsdk]')")
    async with start_vehicle(*IDEAL, "--speedup", "1", realtime="MAVSDK's wall-clock resend") as emu:
        argv = ["--connect", emu.api_url, *IDEAL_VEHICLE, *DESIRED, "--backend", "mavsdk", "--axes", "roll",
                "--repeats", "1", "--thrust-pairs", "0", "--link-silence", "0.25"]
        proc = await spawn_module("offboard.cli", ["verify", *argv, "--arm", "--log-dir", str(tmp_path),
                                                   "--no-status", "--json"], cwd=ROOT)
        out, err = await proc.communicate()
    assert proc.returncode == 0, err.decode()[-3000:]
    report = json.loads(out)
    ratios = {q["name"]: q["ratio"] for q in report["quantities"]}
    assert set(ratios) == {"N_roll", "K_R_roll"} and report["flight"]["backend"] == "mavsdk"
    assert all(abs(r - 1.0) < 0.025 for r in ratios.values()), ratios
    assert report["loop"]["roll"]["measured"] and 0.97 < report["loop"]["roll"]["actuation_gain"] < 1.03
    assert "not measured on pitch, yaw" in report["rate_loop_gains"]["problem"]
