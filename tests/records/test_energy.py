"""offboard.records.energy: ∫P dt over every 2 s window fully in contact, on synthetic records with known integrals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.records.energy import (
    ESTIMATE_COLUMNS,
    EnergyError,
    check_tolerance,
    estimate_error_energy,
    port_energy,
    port_energy_csv,
)
from offboard.records.log import CSV_COLUMNS, StepLog

DT = 0.004  # s: the 250 Hz control loop


def record(t, power_ext, contact, power_z=None, dissipation=None, hamiltonian=None):
    n = len(t)
    zero = np.zeros(n)
    return {"t": np.asarray(t, float), "power_ext": np.asarray(power_ext, float),
            "power_z": zero if power_z is None else np.asarray(power_z, float),
            "dissipation": zero if dissipation is None else np.asarray(dissipation, float),
            "hamiltonian": zero if hamiltonian is None else np.asarray(hamiltonian, float),
            "in_contact": np.asarray(contact, float)}


def test_constant_power_gives_power_times_window():
    t = np.arange(0.0, 10.0 + DT / 2, DT)
    r = port_energy(record(t, np.full(t.size, -0.3), np.ones(t.size)))
    assert r.ext.max_j == pytest.approx(-0.6, abs=1e-9)
    assert r.windows == np.count_nonzero(t + 2.0 <= t[-1] + 1e-9)
    assert r.contact_s == pytest.approx(10.0)
    assert r.ext.quadrature_j == pytest.approx(0.0, abs=1e-12)


def test_a_burst_of_power_is_found_where_it_is():
    # a 1 W pulse for 0.5 s at t = 6 s: every window covering it holds 0.5 J, no window more
    t = np.arange(0.0, 10.0, DT)
    p = np.where((t >= 6.0) & (t < 6.5), 1.0, -0.01)
    r = port_energy(record(t, p, np.ones(t.size)))
    assert r.ext.max_j == pytest.approx(0.5 - 0.015, abs=0.005)
    assert 4.5 - 1e-6 <= r.ext.t_start <= 6.0 + 1e-6
    assert check_tolerance(r, 0.4) is not None  # must fail: 0.49 J generated, tolerance 0.4 J
    assert "0.48" in check_tolerance(r, 0.4) or "0.49" in check_tolerance(r, 0.4)
    assert check_tolerance(r, 0.5) is None


def test_sine_power_integrates_to_its_antiderivative():
    t = np.arange(0.0, 8.0, DT)
    w = 2 * math.pi * 0.3
    r = port_energy(record(t, np.sin(w * t), np.ones(t.size)))
    # max over s of ∫_s^{s+2} sin(w t) dt = (2/w) sin(w) at the best phase
    best = 2.0 / w * math.sin(w * 1.0)
    assert r.ext.max_j == pytest.approx(best, rel=2e-3)
    assert r.ext.quadrature_j < 1e-2  # trapezoid vs rectangle: |p'| dt / 2 x 2 s


def test_only_windows_fully_in_contact_count():
    t = np.arange(0.0, 10.0, DT)
    contact = ((t >= 1.0) & (t < 2.5)) | ((t >= 4.0) & (t < 9.0))
    # energy generated outside the long run (free flight, or the short 1.5 s run) does not count
    p = np.where(t < 3.0, 5.0, 0.1)
    r = port_energy(record(t, p, contact))
    assert r.ext.max_j == pytest.approx(0.2, abs=1e-6)
    assert 4.0 - 1e-9 <= r.ext.t_start <= 7.0
    assert r.contact_s == pytest.approx(1.5 - DT + 5.0 - DT, abs=1e-6)


def test_a_gap_in_time_splits_a_run():
    # 1.5 s + 1.5 s of contact around a 0.5 s hole in the record: no 2 s window fits
    t = np.concatenate([np.arange(0.0, 1.5, DT), np.arange(2.0, 3.5, DT)])
    r = port_energy(record(t, np.ones(t.size), np.ones(t.size)))
    assert r.windows == 0 and math.isnan(r.ext.max_j)
    assert "no 2 s window" in check_tolerance(r, 1.0)  # type: ignore[operator]
    r = port_energy(record(t, np.ones(t.size), np.ones(t.size)), max_gap=1.0)
    assert r.windows > 0 and r.ext.max_j == pytest.approx(2.0, abs=1e-6)


def test_balance_residual_is_zero_for_a_consistent_record():
    t = np.arange(0.0, 6.0, DT)
    pz, pe, d = np.cos(t), 0.2 * np.sin(3 * t), 0.1 + 0.05 * t
    h = np.sin(t) - 0.2 / 3 * np.cos(3 * t) - 0.1 * t - 0.025 * t * t  # H = ∫ (pz + pe - d)
    r = port_energy(record(t, pe, np.ones(t.size), pz, d, h))
    assert r.balance_j < 1e-4
    r = port_energy(record(t, pe, np.ones(t.size), pz, d, h + 0.3 * (t > 3.0)))  # 0.3 J from nowhere
    assert r.balance_j == pytest.approx(0.3, abs=1e-3)
    assert r.z.max_j == pytest.approx(max(math.sin(s + 2) - math.sin(s) for s in t[t <= 4.0]), abs=1e-4)


def test_non_finite_rows_are_left_out():
    t = np.arange(0.0, 5.0, DT)
    p = np.full(t.size, 0.1)
    p[100] = math.nan
    r = port_energy(record(t, p, np.ones(t.size)))
    assert r.ext.max_j == pytest.approx(0.2, abs=1e-6)


@pytest.mark.parametrize(("change", "message"), [
    (lambda c: c.pop("power_ext"), "missing column"),
    (lambda c: c.__setitem__("t", c["t"][::-1].copy()), "strictly increasing"),
    (lambda c: c.__setitem__("power_z", c["power_z"][:-1]), "different lengths"),
])
def test_bad_input_is_refused_with_a_reason(change, message):
    t = np.arange(0.0, 3.0, DT)
    c = record(t, np.zeros(t.size), np.ones(t.size))
    change(c)
    with pytest.raises(EnergyError, match=message):
        port_energy(c)


@pytest.mark.parametrize("kw", [{"window": 0.0}, {"window": math.inf}, {"max_gap": -1.0}])
def test_bad_window_is_refused(kw):
    t = np.arange(0.0, 3.0, DT)
    with pytest.raises(EnergyError, match="> 0"):
        port_energy(record(t, np.zeros(t.size), np.ones(t.size)), **kw)


def test_tolerance_must_be_joules():
    t = np.arange(0.0, 3.0, DT)
    r = port_energy(record(t, np.zeros(t.size), np.ones(t.size)))
    with pytest.raises(EnergyError, match="joules"):
        check_tolerance(r, math.nan)


def test_reads_the_flight_csv_the_app_writes(tmp_path):
    log = StepLog(tmp_path / "flight.csv")
    idx = {c: i for i, c in enumerate(CSV_COLUMNS)}
    for k in range(1000):  # 4 s at 250 Hz, contact from 1 s, P_ext = 0.05 W
        row: list = [0.0] * len(CSV_COLUMNS)
        row[idx["phase"]] = "slide"
        row[idx["t"]] = 10.0 + k * DT
        row[idx["power_ext"]] = 0.05
        row[idx["in_contact"]] = int(k >= 250)
        for c in CSV_COLUMNS[idx["obs_fx"]:]:
            row[idx[c]] = ""
        log.write(row)
    log.close()
    r = port_energy_csv(tmp_path / "flight.csv")
    assert r.ext.max_j == pytest.approx(0.1, abs=1e-6)
    assert r.ext.t_start == pytest.approx(11.0, abs=1e-6)
    assert r.as_dict()["ext_max_j"] == pytest.approx(0.1, abs=1e-6)
    with pytest.raises(EnergyError, match="no such file"):
        port_energy_csv(tmp_path / "none.csv")
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(EnergyError, match="missing column"):
        port_energy_csv(tmp_path / "other.csv")


def estimate_record(t, err_fz, vz, contact, err_ty=None, q=None):
    n = len(t)
    zero = np.zeros(n)
    c = {name: zero for name in ESTIMATE_COLUMNS}
    c = dict(c, t=np.asarray(t, float), in_contact=np.asarray(contact, float), obs_fz=3.0 + np.asarray(err_fz),
             ft_fz=np.full(n, 3.0), vz=np.asarray(vz, float))
    if err_ty is not None:
        c.update(obs_ty=-0.6 + np.asarray(err_ty), ft_ty=np.full(n, -0.6), q=np.asarray(q, float))
    return c


def test_estimate_error_energy_constant_error_meets_its_bound():
    # 0.5 N of normal-force error while the tip moves at 0.1 m/s: 0.1 J over 2 s, and Cauchy-Schwarz is tight
    t = np.arange(0.0, 5.0, DT)
    r = estimate_error_energy(estimate_record(t, np.full(t.size, 0.5), np.full(t.size, 0.1), np.ones(t.size)))
    assert r.actual_j == pytest.approx(0.1, abs=1e-6)
    assert r.bound_j == pytest.approx(0.1, abs=1e-6)


def test_estimate_error_energy_bound_covers_an_oscillation_and_the_torque_part():
    t = np.arange(0.0, 6.0, DT)
    w = 2 * math.pi * 1.0
    # force error in phase with the velocity (does work), torque error in quadrature with the rate (does none)
    c = estimate_record(t, 0.3 * np.sin(w * t), 0.05 * np.sin(w * t), np.ones(t.size),
                        err_ty=0.05 * np.cos(w * t), q=0.2 * np.sin(w * t))
    r = estimate_error_energy(c)
    assert r.actual_j == pytest.approx(0.3 * 0.05 * 0.5 * 2.0, rel=1e-2)  # mean of sin² = 1/2
    assert r.bound_j == pytest.approx(r.actual_j + 0.05 * 0.2 * 0.5 * 2.0, rel=1e-2)  # + the torque term's bound
    assert r.bound_j >= r.actual_j


def test_estimate_error_energy_needs_the_estimate_and_the_sensor():
    t = np.arange(0.0, 3.0, DT)
    c = estimate_record(t, np.zeros(t.size), np.zeros(t.size), np.ones(t.size))
    c["ft_fz"] = np.full(t.size, math.nan)  # a flight without the FT sensor: nothing to compare with
    r = estimate_error_energy(c)
    assert r.windows == 0 and math.isnan(r.bound_j)
    del c["obs_fx"]
    with pytest.raises(EnergyError, match=r"missing column.*obs_fx"):
        estimate_error_energy(c)
