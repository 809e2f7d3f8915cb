"""The batched simulator (sim.batch) against the single-case runner (sim.scenarios.run_case): states within 1e-9 at
every sample, metrics equal (event times within one control step), the same verdict and time for a case that
diverges or fails safe; every kind (contact flat and rough, impulse, fall) and the wrench known or not."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.batch import run_batch, structure_key, unbatchable
from sim.closed_loop import ClosedLoopDivergedError, ClosedLoopFailsafeError
from sim.scenarios import load_scenario, run_case

EVENT_TIMES = {"time_of_max_penetration", "time_to_first_contact", "time_out_of_contact_after_first",
               "time_to_lasting_contact", "contact_settling_time", "time_of_peak", "settling_time_2pct"}


def _states(res) -> np.ndarray:
    s = res.series
    return np.column_stack((s.position, s.velocity, s.quaternion, s.rates))


def _check_equal(scn, items):
    results = run_batch(items, keep_states=True)
    for (one, case), got in zip(items, results, strict=True):
        ref = run_case(one, 0)
        assert got.error is None, got.error
        assert np.max(np.abs(_states(ref) - got.states)) < 1e-9, case.label
        assert got.params == ref.params
        assert got.notes == ref.notes
        assert set(got.metrics) == set(ref.metrics)
        for k, v in ref.metrics.items():
            if k in EVENT_TIMES and v is not None and got.metrics[k] is not None:
                assert abs(got.metrics[k] - v) <= one.control_dt + 1e-12, (case.label, k)
            elif isinstance(v, float):
                assert math.isclose(got.metrics[k], v, rel_tol=1e-9, abs_tol=1e-9), (case.label, k, got.metrics[k], v)
            else:
                assert got.metrics[k] == v, (case.label, k)
    return results


def _single(scn, case, **changes):
    """A one-case scenario (as a sweep builds them) from ``scn`` with ``case`` and ``changes``."""
    return replace(scn, cases=(case,), **changes)


def test_fig6_cases_equal_the_single_case_runner():
    scn = load_scenario("fig6")
    picks = [scn.cases[0], scn.cases[4], scn.cases[5]]  # m_d 0.5, N = 10 I, and the wrench unknown
    assert not picks[2].known_wrench
    items = [(_single(scn, c, duration=4.0), c) for c in picks]
    assert len({structure_key(s) for s, _ in items}) == 1
    _check_equal(scn, items)


def test_rough_ceiling_impulse_and_fall_equal_the_single_case_runner():
    fig7, fig4, fig3 = load_scenario("fig7"), load_scenario("fig4"), load_scenario("fig3")
    items = [(_single(fig7, fig7.cases[0], duration=7.0), fig7.cases[0]),
             (_single(fig4, fig4.cases[0], duration=4.0), fig4.cases[0]),
             (_single(fig3, fig3.cases[2], duration=2.0), fig3.cases[2])]
    assert [unbatchable(s) for s, _ in items] == [None, None, None]
    res = _check_equal(None, items)
    assert res[0].metrics["contact_losses"] >= 1  # the bulge: the contact is lost and re-established


def test_a_diverging_and_a_failing_safe_case_stop_as_in_the_single_case_runner():
    scn = load_scenario("fig6")
    c0 = scn.cases[0]
    fast = replace(c0, desired=replace(c0.desired, mass=0.004))  # k_T_bar / m_d x control_dt = 2.5: unstable hold
    tilted = _single(scn, c0, duration=1.0, initial=replace(scn.initial, quaternion=(math.cos(0.7), 0.0,
                                                                                      math.sin(0.7), 0.0)))
    items = [(_single(scn, fast, duration=1.0), fast), (tilted, c0), (_single(scn, c0, duration=1.0), c0)]
    got = run_batch(items)
    with pytest.raises(ClosedLoopDivergedError) as div:
        run_case(items[0][0], 0)
    assert not isinstance(div.value, ClosedLoopFailsafeError)
    assert got[0].error_kind == "diverged"
    assert f"t = {div.value.t:.4g} s" in got[0].error
    with pytest.raises(ClosedLoopFailsafeError) as fs:
        run_case(tilted, 0)
    assert got[1].error_kind == "failsafe" and "Euler guard band" in got[1].error
    assert f"t = {fs.value.t:.4g} s" in got[1].error
    assert got[2].error is None and got[2].metrics == run_case(items[2][0], 0).metrics  # the others go on


def test_what_the_batch_does_not_cover_is_named():
    scn = load_scenario("fig3")
    assert "continuous" in unbatchable(replace(scn, continuous=True))
    with pytest.raises(ValueError, match="continuous"):
        run_batch([(replace(scn, continuous=True), scn.cases[0])])
