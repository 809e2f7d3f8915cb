"""The paper's experiments (sim.scenarios): files, the paper's qualitative claims, metrics and the CLI."""

from __future__ import annotations

import copy
import json
import re
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from offboard.physics.params import ParameterError
from sim.closed_loop import ClosedLoopDivergedError, ClosedLoopFailsafeError
from sim.contact import FlatCeiling, RoughCeiling
from sim.scenarios import METRIC_DOCS, SCENARIO_DIR, load_scenario, main, run_case, run_scenario

VEHICLE_FILE = (SCENARIO_DIR.parent / "vehicles" / "quad_x.toml").resolve()


def _raw(name: str) -> dict:
    with (SCENARIO_DIR / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def fig6():
    """Every fig6 case, full length (about 0.2 s each)."""
    return {r.label: r for r in run_scenario("fig6")}


@pytest.fixture(scope="module")
def fig7():
    return run_scenario("fig7")


def test_files_carry_the_papers_values():
    for name in ("fig3", "fig4", "fig6", "fig7"):
        s = load_scenario(name)
        assert s.vehicle.mass == 1.0 and s.vehicle.gravity == 9.81 and s.vehicle.k_d == 1.0
        assert s.body.drag == (0.5, 0.5, 0.5)
        assert s.control_dt == 0.001
        assert s.notes and s.thrust_limit == 20.0  # 4 x 5 N in quad_x.toml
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
        # docs/conventions.md: the vehicle starts hovering level at rest with the tip on the plane (CoG at z = 0).
        st = s.initial
        assert st.position == (0.0, 0.0, 0.0) and st.velocity == (0.0, 0.0, 0.0) and st.rates == (0.0, 0.0, 0.0)
        assert s.contact.tip_z(st.position, st.quaternion) == pytest.approx(s.contact.ceiling(0.2), abs=1e-15)
    assert isinstance(load_scenario("fig6").contact.ceiling, FlatCeiling)
    rough = load_scenario("fig7").contact.ceiling
    assert isinstance(rough, RoughCeiling) and rough.amplitude == 0.03 and rough.height == -0.2
    f6 = load_scenario("fig6")
    bench = f6.cases[0]
    assert bench.desired.mass == 0.5 and bench.desired.inertia == ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))
    # The paper's five cases know the contact wrench; our three extra cases do not.
    assert [c.known_wrench for c in f6.cases] == [True] * 5 + [False] * 3
    assert all(c.known_wrench for c in load_scenario("fig7").cases)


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
        assert m["peak_thrust"] <= m["thrust_limit"] and not m["thrust_limit_exceeded"] and r.notes == []


def test_fig4_smaller_inertia_rolls_further_and_needs_a_larger_generalised_torque():
    """Peak roll falls with N. The body torque τ̄ is ≈ −τ_e = −1 N m for every N (J ≪ N): the paper's "smaller
    inertia requires higher torques" is carried by the generalised input τ of (40), via its (N⁻¹ − I) τ_e term."""
    res = run_scenario("fig4", duration=4.0)
    peaks = [r.metrics["peak_roll"] for r in res]
    inertias = [r.params["desired_inertia_N"][0] for r in res]
    assert inertias == sorted(inertias)
    assert peaks[0] > peaks[1] > peaks[2] > 0.05
    assert all(r.metrics["max_pitch_yaw"] < 1e-6 for r in res)  # a pure roll disturbance stays in roll
    body = [r.metrics["peak_roll_torque_body"] for r in res]
    gen = [r.metrics["peak_roll_tau_generalised"] for r in res]
    assert body == pytest.approx([1.0, 1.0, 1.0], abs=0.01)
    assert gen[0] > 3.0 * gen[1] and gen[1] > gen[2]
    # During the pulse τ_x ≈ (1/N − 1) τ_e + ... : at N = 0.3 the compensation alone is 2.33 rad/s^2.
    assert gen[0] > (1.0 / 0.3 - 1.0)
    assert res[0].series.tau.shape == res[0].series.torque.shape


def test_fig4_settles():
    r = run_case("fig4", 2)
    assert r.metrics["settling_time_2pct"] is not None and r.metrics["settling_time_2pct"] < 13.0
    assert abs(r.metrics["final_roll"]) < 0.02 * r.metrics["peak_roll"]


def test_fig6_bench_case_penetration_matches_the_paper(fig6):
    """From the docs/conventions.md start (tip on the plane) the bench case gives 3.8 mm max / 0.37 mm final penetration
    (paper: 4 mm / 0.3 mm); the bands catch a changed start, contact law or controller."""
    bench = fig6["m_d = 0.5 kg, N = I"]
    m = bench.metrics
    assert bench.series.t[-1] == pytest.approx(10.0)
    assert 2e-3 < m["max_penetration"] < 6e-3  # paper: 4 mm
    assert 1e-4 < m["final_penetration"] < 1e-3  # paper: 0.3 mm
    assert m["contact_losses"] == 0 and bench.contact["in_contact"][-1]
    assert m["final_speed_x"] > 1.0  # it slides along +x
    assert m["final_pitch"] == pytest.approx(-0.15, abs=0.02)
    assert m["peak_thrust"] <= m["thrust_limit"] and bench.notes == []


def test_fig6_smaller_mass_establishes_contact_faster(fig6):
    """The paper's "a smaller mass establishes the contact faster", backed by ``time_of_max_penetration`` (how
    long the tip takes to load the contact, ≈ π √(m_d / k_wall)) and ``contact_settling_time`` (the bounce has
    died out: in contact with |ṫ_z| <= 1 mm/s from then on). Not by ``time_to_first_contact``: from the
    docs/conventions.md start the tip is on the plane at t = 0 in every case."""
    ms = [fig6[f"m_d = {m} kg, N = I"].metrics for m in ("0.5", "1", "2")]
    assert [m["time_to_first_contact"] for m in ms] == [0.0, 0.0, 0.0]
    loads = [m["time_of_max_penetration"] for m in ms]
    settles = [m["contact_settling_time"] for m in ms]
    assert loads[0] < loads[1] < loads[2]
    for t, md in zip(loads, (0.5, 1.0, 2.0), strict=True):
        assert t == pytest.approx(np.pi * np.sqrt(md / 2000.0), rel=0.1)
    assert settles[0] < settles[1] < settles[2]
    assert all(m["time_to_lasting_contact"] == 0.0 and m["contact_losses"] == 0 for m in ms)


def test_fig6_inertia_barely_matters_when_the_wrench_is_known_and_matters_when_not(fig6):
    """Known contact wrench (paper): the rotational loop N η̈ + K̄_R η̇ + K_P e = τ_e is overdamped for every N
    that (36) admits, so N = 0.1 I, I, 10 I agree to about 1 % (the paper's inertia claim is not reproduced). Unknown
    wrench: N η̈ + K̄_R η̇ + K_P e = N T J⁻¹ τ_e, a larger N tilts further and loses the contact."""
    known = [fig6[f"m_d = 1 kg, N = {n}"].metrics for n in ("0.1 I", "I", "10 I")]
    for key in ("max_penetration", "final_penetration", "final_pitch", "final_speed_x", "min_pitch"):
        vals = [m[key] for m in known]
        assert max(vals) - min(vals) <= 0.015 * max(abs(v) for v in vals), (key, vals)
    unknown = [fig6[f"m_d = 1 kg, N = {n}, wrench unknown"] for n in ("0.1 I", "I", "10 I")]
    assert all(not r.params["known_wrench"] for r in unknown)
    small, unit, big = (r.metrics for r in unknown)
    assert small["contact_losses"] == 0 and unknown[0].contact["in_contact"][-1]
    assert unit["time_out_of_contact_after_first"] > 5.0 and big["time_out_of_contact_after_first"] > 5.0
    assert small["min_pitch"] > unit["min_pitch"] > big["min_pitch"]
    assert big["min_pitch"] < -0.6 and not big["pitch_guard_hit"]
    # The paper's cases are untouched by the extra ones: the known-wrench N = I case stays in contact.
    assert fig6["m_d = 1 kg, N = I"].metrics["contact_losses"] == 0


def test_fig6_thrust_beyond_the_vehicle_is_reported(fig6):
    heavy = fig6["m_d = 2 kg, N = I"]
    m = heavy.metrics
    assert m["thrust_limit"] == 20.0 and m["peak_thrust"] > 30.0 and m["thrust_limit_exceeded"]
    assert any("exceeds" in n and "ideal" in n for n in heavy.notes)
    assert m["peak_thrust"] == pytest.approx(float(heavy.series.thrust.max()), abs=1e-6)


def test_fig7_contact_is_re_established_after_bulge_and_dent(fig7):
    for r in fig7:
        m = r.metrics
        assert m["contact_losses"] >= 1  # the rough surface does knock it off
        assert r.contact["in_contact"][-1]
        assert m["time_to_lasting_contact"] < 8.0
        assert m["time_out_of_contact_after_first"] < 0.2 * 10.0
    # Known wrench: the inertia order of the paper's Fig. 7 is not reproduced; the cases agree to about 1 %.
    lasting = [r.metrics["time_to_lasting_contact"] for r in fig7]
    assert max(lasting) - min(lasting) < 0.02 * max(lasting)


def test_desired_overrides_and_validation():
    r = run_case("fig4", 0, desired_inertia=(2.0, 2.0, 2.0), duration=2.0)
    assert r.params["desired_inertia_N"] == [2.0, 2.0, 2.0] and "N = diag(2, 2, 2)" in r.label
    with pytest.raises(ParameterError, match="K_R_bar - k_d N"):
        run_case("fig4", 0, desired_inertia=(6.0, 6.0, 6.0))
    with pytest.raises(ParameterError, match="case index"):
        run_case("fig4", 7)
    with pytest.raises(ParameterError, match="not found"):
        load_scenario("fig5")
    with pytest.raises(ParameterError, match="shorter than one control period"):
        run_case("fig4", 0, duration=0.0005)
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
    # An override keeps the case's known_wrench, and says so in the label.
    over = run_case(raw, 5, desired_mass=1.2, duration=0.01)
    assert "wrench unknown" in over.label and over.params["known_wrench"] is False


def test_divergence_is_reported_with_time_and_what_to_change():
    with pytest.raises(ClosedLoopDivergedError, match=r"diverged at t = .* raise m_d / N or shorten control_dt"):
        run_case("fig3", 0, desired_mass=1e-9, duration=0.5)
    with pytest.raises(ClosedLoopDivergedError) as info:
        run_case("fig4", 0, desired_inertia=(0.001, 0.001, 0.001), duration=1.5)
    # Nothing excites the too-fast loop before the torque pulse starts at t = 1 s.
    assert 1.0 <= info.value.t < 1.5 and "N^-1 K_R_bar" in str(info.value)


def test_a_scenario_entering_the_guard_band_stops_as_the_app_would(capsys):
    """Sampled, each sample goes through the app's control cycle: a start at pitch 83 deg (inside the Remark-2
    guard band) fails safe at once, and the message says so (no divergence hint); the CLI exits with 2."""
    raw = _raw("fig3")
    raw["initial"]["euler"] = [0.0, 1.45, 0.0]
    raw["duration"] = 0.1
    with pytest.raises(ClosedLoopFailsafeError, match=r"scenario fig3 .*failed safe at t = 0 s: attitude pitch 83 deg "
                                                      r"in the Euler guard band") as info:
        run_case(raw, 0)
    assert "raise m_d" not in str(info.value)
    raw["continuous"] = True  # the continuous law (no cycle) goes on and flags it
    assert run_case(raw, 0).metrics["pitch_guard_hit"] is True


def _write_variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    text = text.replace('file = "../vehicles/quad_x.toml"', f'file = "{VEHICLE_FILE.as_posix()}"')
    assert old in text, old
    p = tmp_path / f"{name}_variant.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    "name, old, new, key, expected",
    [
        ("fig6", "known_wrench = true ", 'known_wrench = "false" ', "known_wrench", "a boolean"),
        ("fig6", "continuous = false", "continuous = 0", "continuous", "a boolean"),
        ("fig6", "\nknown_wrench = false", '\nknown_wrench = "no"', "known_wrench", "a boolean"),
        ("fig6", "duration = 10.0 ", 'duration = "10" ', "duration", "a finite number > 0"),
        ("fig6", "duration = 10.0 ", "duration = -1.0 ", "duration", "a finite number > 0"),
        ("fig6", "duration = 10.0 ", "duration = 0.0001 ", "duration", "shorter than one control period"),
        ("fig6", "physics_substeps = 1 ", "physics_substeps = 1.5 ", "physics_substeps", "an integer >= 1"),
        ("fig6", "physics_substeps = 1 ", "physics_substeps = true ", "physics_substeps", "an integer >= 1"),
        ("fig6", "mass = 1.0                         # kg", 'mass = "1.0" # kg', "mass", "a finite number > 0"),
        ("fig6", "stiffness = 2000.0 ", "stiffness = true ", "stiffness", "a finite number > 0"),
        ("fig6", 'friction_velocity = "tip"', 'friction_velocity = "tool"', "friction_velocity", "one of"),
        ("fig6", "height = -0.2 ", 'height = "-0.2" ', "height", "a finite number"),
        ("fig6", "position = [0.0, 0.0, 0.0]", "position = [0.0, 0.0]", "position", "an array of 3"),
        ("fig6", "z = [19.62, 0.0, 0.0, 0.0]", "z = [19.62, 0.0, 0.0]", "z", "an array of 4"),
        ("fig6", "inertia = [1.0, 1.0, 1.0]", 'inertia = "I"', "inertia", "a number, an array of 3 or 9"),
        ("fig6", 'label = "m_d = 0.5 kg, N = I"', "label = 5", "label", "a string"),
        ("fig6", 'kind = "contact"', 'kind = "slide"', "kind", "one of the strings"),
        ("fig4", "start = 1.0 ", 'start = "1" ', "start", "a finite number"),
        ("fig4", "torque_body = [1.0, 0.0, 0.0]", "torque_body = [true, 0.0, 0.0]", "torque_body", "an array of 3"),
        ("fig3", "drag = [0.5, 0.5, 0.5]", "drag = 0.5", "drag", "an array of 3"),
    ],
)
def test_scenario_file_types_are_checked(tmp_path, name, old, new, key, expected):
    """A value of the wrong TOML type (or range) is refused with a message naming the file, the key and the
    expected type; it is never converted (``"false"`` is not false)."""
    path = _write_variant(tmp_path, name, old, new)
    with pytest.raises(ParameterError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg and key in msg and expected in msg, msg


def test_scenario_file_notes_and_metric_definitions_in_json(capsys):
    assert main(["fig6", "--json", "--no-plot", "--duration", "0.2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["notes"] == load_scenario("fig6").notes and "not reproduced" in doc["notes"]
    assert len(doc["cases"]) == 8 and all(isinstance(c["notes"], list) for c in doc["cases"])
    used = {k for c in doc["cases"] for k in c["metrics"]}
    assert used == set(doc["metric_definitions"]) and used <= set(METRIC_DOCS)
    assert [c["params"]["known_wrench"] for c in doc["cases"]] == [True] * 5 + [False] * 3


def test_cli_json(capsys, tmp_path):
    rc = main(["fig3", "--json", "--out", str(tmp_path), "--duration", "0.3", "--desired-mass", "0.7"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    assert doc["scenario"] == "fig3" and len(doc["cases"]) == 1
    case = doc["cases"][0]
    assert case["params"]["desired_mass"] == 0.7
    assert set(case["metrics"]) >= {"terminal_speed", "steady_thrust", "peak_thrust", "thrust_limit"}
    png = tmp_path / "fig3.png"
    assert doc["figure"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_contact_json_metrics(capsys):
    assert main(["fig7", "--json", "--no-plot", "--duration", "1.0", "--desired-inertia", "2,2,2"]) == 0
    m = json.loads(capsys.readouterr().out)["cases"][0]["metrics"]
    for key in ("max_penetration", "final_penetration", "time_to_first_contact", "time_to_lasting_contact",
                "contact_settling_time", "time_of_max_penetration", "time_out_of_contact_after_first",
                "final_pitch", "peak_thrust", "thrust_limit"):
        assert key in m


def test_cli_warns_when_the_thrust_exceeds_the_vehicle(capsys):
    assert main(["fig6", "--no-plot", "--desired-mass", "2", "--duration", "0.5"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"warning: fig6 \[m_d = 2 kg\]: peak thrust 3\d\.\d N exceeds .* 20 N \(4 x 5 N in "
                     r"quad_x\.toml\); the actuator here is ideal", err), err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["fig9"], "not found"),
        (["no/such/file.toml"], "not found"),
        (["fig3", "--desired-mass", "-1"], "desired-mass"),
        (["fig3", "--desired-mass", "0"], "desired-mass"),
        (["fig3", "--desired-mass", "nan"], "desired-mass"),
        (["fig3", "--desired-mass", "inf"], "desired-mass"),
        (["fig3", "--desired-mass", "abc"], "invalid float"),
        (["fig3", "--desired-inertia", "1,2"], "1, 3"),
        (["fig3", "--desired-inertia", "1,,2"], "numbers separated by commas"),
        (["fig3", "--desired-inertia", "a,b,c"], "numbers separated by commas"),
        (["fig3", "--desired-inertia", "nan,1,1"], "finite"),
        (["fig3", "--desired-inertia=-1,1,1"], "positive definite"),
        (["fig3", "--desired-inertia", "1,2,3,4,5,6,7,8,9"], "symmetric"),
        (["fig3", "--duration", "0"], "duration"),
        (["fig3", "--duration", "-2"], "duration"),
        (["fig3", "--duration", "nan"], "duration"),
        (["fig3", "--duration", "1e9"], "duration"),
        (["fig3", "--duration", "0.0004"], "shorter than one control period"),
        (["fig4", "--desired-inertia", "6,6,6"], "K_R_bar"),
        (["fig3", "--desired-mass", "1e-9"], "diverged at t = "),
        (["fig4", "--desired-inertia", "0.001,0.001,0.001"], "raise m_d / N or shorten control_dt"),
        (["fig3", "--bogus"], "unrecognized"),
        ([], "required"),
    ],
)
def test_cli_bad_arguments_exit_2_without_traceback(argv, msg, capsys, tmp_path):
    assert main([*argv, "--no-plot"] if argv else argv) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err, err


def test_cli_bad_files_exit_2_naming_the_file(tmp_path, capsys):
    bad_toml = tmp_path / "broken.toml"
    bad_toml.write_text("name = 'x\n")
    typed = _write_variant(tmp_path, "fig6", "known_wrench = true ", 'known_wrench = "false" ')
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00name")
    for path, msg in ((bad_toml, "not valid TOML"), (typed, "known_wrench must be a boolean"),
                      (binary, "not valid TOML"), (tmp_path, "cannot read")):
        assert main([str(path), "--no-plot"]) == 2
        err = capsys.readouterr().err
        assert str(path) in err and msg in err and "Traceback" not in err, err
    out_file = tmp_path / "a_file"
    out_file.write_text("")
    assert main(["fig3", "--duration", "0.01", "--out", str(out_file)]) == 2
    assert "cannot write the figure" in capsys.readouterr().err


def test_cli_without_matplotlib_still_prints_json(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "sim.plots", None)  # makes importing sim.plots raise ImportError
    assert main(["fig3", "--json", "--duration", "0.1", "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["figure"] is None and "matplotlib" in doc["note"] and "matplotlib" in cap.err


def test_contact_series_matches_the_contact_model():
    """The vectorised ToolContact.readings of the run equals the scalar law at every tested sample."""
    r = run_case("fig7", 1, duration=6.0)
    s, c = r.series, r.contact
    scn = load_scenario("fig7")
    i_max = int(np.argmax(c["penetration"]))
    out = np.nonzero(~c["in_contact"])[0]
    for i in (0, i_max, int(out[0]), int(out[-1]), len(s.t) // 3, len(s.t) - 1):
        reading = scn.contact.reading(tuple(s.position[i]), tuple(s.velocity[i]), tuple(s.quaternion[i]),
                                      tuple(s.rates[i]))
        assert reading.in_contact == bool(c["in_contact"][i])
        assert reading.penetration == pytest.approx(c["penetration"][i], rel=1e-9, abs=1e-15)
        assert reading.gap == pytest.approx(c["gap"][i], rel=1e-9, abs=1e-15)
        assert reading.surface_z == pytest.approx(c["surface_z"][i], rel=1e-12)
        assert reading.tip_position[0] == pytest.approx(c["tip_x"][i], rel=1e-12)
        assert reading.tip_velocity[2] == pytest.approx(c["tip_vz"][i], rel=1e-9, abs=1e-12)
        assert reading.force_world[0] == pytest.approx(c["force_x"][i], rel=1e-9, abs=1e-15)
        assert reading.force_world[2] == pytest.approx(c["force_z"][i], rel=1e-9, abs=1e-15)
        # The controller was told exactly this wrench at the sample (known_wrench = true).
        assert s.force_ext[i] == pytest.approx(reading.force_world, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("name", ["fig4", "fig6", "fig7"])
def test_every_figure_kind_is_written(name, tmp_path, capsys):
    assert main([name, "--out", str(tmp_path), "--duration", "0.5", "--desired-mass", "1.0"]) == 0
    png = tmp_path / f"{name}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert f"figure: {png}" in capsys.readouterr().out


def test_the_whole_fig6_figure_with_its_extra_cases(tmp_path, capsys):
    assert main(["fig6", "--out", str(tmp_path), "--duration", "1.0"]) == 0
    assert (tmp_path / "fig6.png").stat().st_size > 40_000
