"""The paper's experiments (sim.scenarios): files, the paper's qualitative claims, metrics and the CLI."""

from __future__ import annotations

import copy
import json
import sys
import tomllib

import numpy as np
import pytest

from offboard.physics.params import ParameterError
from sim.contact import FlatCeiling, RoughCeiling
from sim.scenarios import SCENARIO_DIR, load_scenario, main, run_case, run_scenario


def _raw(name: str) -> dict:
    with (SCENARIO_DIR / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)


def test_files_carry_the_papers_values():
    for name in ("fig3", "fig4", "fig6", "fig7"):
        s = load_scenario(name)
        assert s.vehicle.mass == 1.0 and s.vehicle.gravity == 9.81 and s.vehicle.k_d == 1.0
        assert s.body.drag == (0.5, 0.5, 0.5)
        assert s.control_dt == 0.001
    f3 = load_scenario("fig3")
    assert {c.desired.mass for c in f3.cases} == {0.5, 1.0, 2.0}
    assert all(c.desired.damping_thrust == 50.0 and c.desired.damping_rot[0][0] == 5.0
               and c.desired.stiffness[1][1] == 2.0 and c.z == (0, 0, 0, 0) for c in f3.cases)
    f4 = load_scenario("fig4")
    assert [c.desired.inertia[0][0] for c in f4.cases] == [0.3, 1.0, 3.0]
    assert all(c.z == (9.81, 0.0, 0.0, 0.0) for c in f4.cases)
    assert f4.pulses[0].torque_body == (1.0, 0.0, 0.0) and f4.pulses[0].duration == 1.0
    for name, kp, kt in (("fig6", 5.5, 10.0), ("fig7", 10.0, 15.0)):
        s = load_scenario(name)
        assert s.known_wrench
        p = s.contact.params
        assert p.tool_offset == (0.2, 0.0, -0.2) and p.stiffness == 2000.0 and p.friction == 0.1
        for c in s.cases:
            d = c.desired
            assert d.attitude == (0.0, -0.15, 0.0) and d.stiffness[0][0] == kp and d.damping_thrust == kt
            assert d.damping_rot[2][2] == 50.0 and c.z == (19.62, 0.0, 0.0, 0.0)
    assert isinstance(load_scenario("fig6").contact.ceiling, FlatCeiling)
    rough = load_scenario("fig7").contact.ceiling
    assert isinstance(rough, RoughCeiling) and rough.amplitude == 0.03 and rough.height == -0.2
    bench = load_scenario("fig6").cases[0]
    assert bench.desired.mass == 0.5 and bench.desired.inertia == ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))


def test_fig3_bigger_desired_mass_falls_faster():
    res = run_scenario("fig3", duration=1.0)
    speeds = [r.metrics["terminal_speed"] for r in res]
    masses = [r.params["desired_mass"] for r in res]
    assert masses == sorted(masses)
    assert speeds == sorted(speeds) and speeds[0] > 0.0 and speeds[-1] > 3.0 * speeds[0]
    for r in res:
        m = r.metrics
        assert m["terminal_speed"] == pytest.approx(m["terminal_speed_predicted"], rel=1e-3)
        # The thrust carries almost all the weight (drag takes the rest): 9.81 - 0.5 v.
        assert m["steady_thrust"] == pytest.approx(9.81 - 0.5 * m["terminal_speed"], rel=1e-3)
        assert m["max_Hd_increase_per_step"] < 0.0  # free fall with z = w_e = 0 only loses energy


def test_fig4_smaller_inertia_rolls_further():
    res = run_scenario("fig4", duration=4.0)
    peaks = [r.metrics["peak_roll"] for r in res]
    inertias = [r.params["desired_inertia_N"][0] for r in res]
    assert inertias == sorted(inertias)
    assert peaks[0] > peaks[1] > peaks[2] > 0.05
    assert all(r.metrics["max_pitch_yaw"] < 1e-6 for r in res)  # a pure roll disturbance stays in roll


def test_fig4_settles():
    r = run_case("fig4", 2)
    assert r.metrics["settling_time_2pct"] is not None and r.metrics["settling_time_2pct"] < 13.0
    assert abs(r.metrics["final_roll"]) < 0.02 * r.metrics["peak_roll"]


def test_fig6_bench_case_and_smaller_mass_establishes_contact_faster():
    bench = run_case("fig6", 0)
    m = bench.metrics
    assert bench.series.t[-1] == pytest.approx(10.0)
    assert 1e-3 < m["max_penetration"] < 2e-2  # paper: 4 mm
    assert 1e-4 < m["final_penetration"] < 1e-3  # paper: 0.3 mm
    assert m["time_to_first_contact"] is not None and bench.contact["in_contact"][-1]
    assert m["final_speed_x"] > 1.0  # it slides along +x
    est = [run_case("fig6", i, duration=3.0).metrics["time_to_established_contact"] for i in (0, 1, 2)]
    assert est[0] < est[1] < est[2]


def test_fig7_contact_is_re_established_after_bulge_and_dent():
    for i in range(len(load_scenario("fig7").cases)):
        r = run_case("fig7", i)
        m = r.metrics
        assert m["contact_losses"] >= 1  # the rough surface does knock it off
        assert r.contact["in_contact"][-1]
        assert m["time_to_established_contact"] < 8.0
        assert m["time_out_of_contact_after_first"] < 0.2 * 10.0


def test_desired_overrides_and_validation():
    r = run_case("fig4", 0, desired_inertia=(2.0, 2.0, 2.0), duration=2.0)
    assert r.params["desired_inertia_N"] == [2.0, 2.0, 2.0] and "N = diag(2, 2, 2)" in r.label
    with pytest.raises(ParameterError, match="K_R_bar - k_d N"):
        run_case("fig4", 0, desired_inertia=(6.0, 6.0, 6.0))
    with pytest.raises(ParameterError, match="case index"):
        run_case("fig4", 7)
    with pytest.raises(ParameterError, match="not found"):
        load_scenario("fig5")
    raw = _raw("fig6")
    bad = copy.deepcopy(raw)
    bad["contact"]["stifness"] = 1.0
    with pytest.raises(ParameterError, match="stifness"):
        load_scenario(bad)
    bad = copy.deepcopy(raw)
    bad["desired"]["inertia"] = [60.0, 60.0, 60.0]
    with pytest.raises(ParameterError, match=r"eq\. 36"):
        load_scenario(bad)
    ok = copy.deepcopy(raw)
    ok["duration"] = 0.2
    assert run_case(ok, 0).series.t[-1] == pytest.approx(0.2)


def test_cli_json(capsys, tmp_path):
    rc = main(["fig3", "--json", "--out", str(tmp_path), "--duration", "0.3", "--desired-mass", "0.7"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    assert doc["scenario"] == "fig3" and len(doc["cases"]) == 1
    case = doc["cases"][0]
    assert case["params"]["desired_mass"] == 0.7
    assert set(case["metrics"]) >= {"terminal_speed", "steady_thrust"}
    png = tmp_path / "fig3.png"
    assert doc["figure"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_contact_json_metrics(capsys):
    assert main(["fig7", "--json", "--no-plot", "--duration", "1.0", "--desired-inertia", "2,2,2"]) == 0
    m = json.loads(capsys.readouterr().out)["cases"][0]["metrics"]
    for key in ("max_penetration", "final_penetration", "time_to_first_contact",
                "time_out_of_contact_after_first", "final_pitch"):
        assert key in m


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["fig9"], "not found"),
        (["fig3", "--desired-mass", "-1"], "desired-mass"),
        (["fig3", "--desired-mass", "abc"], "invalid float"),
        (["fig3", "--desired-inertia", "1,2"], "1, 3"),
        (["fig3", "--duration", "0"], "duration"),
        (["fig4", "--desired-inertia", "6,6,6"], "K_R_bar"),
        (["fig3", "--bogus"], "unrecognized"),
        ([], "required"),
    ],
)
def test_cli_bad_arguments_exit_2_without_traceback(argv, msg, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


def test_cli_without_matplotlib_still_prints_json(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "sim.plots", None)  # makes importing sim.plots raise ImportError
    assert main(["fig3", "--json", "--duration", "0.1", "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["figure"] is None and "matplotlib" in doc["note"] and "matplotlib" in cap.err


def test_contact_series_matches_the_contact_model():
    r = run_case("fig6", 1, duration=1.0)
    s, c = r.series, r.contact
    scn = load_scenario("fig6")
    i = int(np.argmax(c["penetration"]))
    reading = scn.contact.reading(tuple(s.position[i]), tuple(s.velocity[i]), tuple(s.quaternion[i]),
                                  tuple(s.rates[i]))
    assert reading.penetration == pytest.approx(c["penetration"][i], rel=1e-9)
    assert reading.force_world[0] == pytest.approx(c["force_x"][i], rel=1e-9)
    # The controller was told exactly this wrench at the sample (known_wrench = true).
    assert s.force_ext[i] == pytest.approx(reading.force_world, rel=1e-9)


@pytest.mark.parametrize("name", ["fig4", "fig6", "fig7"])
def test_every_figure_kind_is_written(name, tmp_path, capsys):
    assert main([name, "--out", str(tmp_path), "--duration", "0.5", "--desired-mass", "1.0"]) == 0
    png = tmp_path / f"{name}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert f"figure: {png}" in capsys.readouterr().out
