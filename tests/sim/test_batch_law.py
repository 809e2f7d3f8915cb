"""The batched law (sim.batch_law) equals the scalar law (offboard.physics.idapbc) to 1e-12, case by case, over random
vehicles, desired bodies (diagonal and full gains), states (guard band and yaw wrap included), wrenches and z."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics.idapbc import IdaPbcController
from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams
from sim.batch_law import BatchLaw

FIELDS = ("thrust", "torque", "tau", "euler_rates", "hamiltonian", "kinetic", "potential", "power_z", "power_ext",
          "dissipation")


def _spd(rng: np.random.Generator, lo: float, hi: float, full: bool) -> np.ndarray:
    d = rng.uniform(lo, hi, 3)
    if not full:
        return np.diag(d)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q @ np.diag(d) @ q.T


def _case(rng: np.random.Generator, full: bool) -> tuple[VehicleParams, DesiredPhysics, np.ndarray]:
    J = _spd(rng, 0.01, 0.05, full)
    v = VehicleParams(rng.uniform(0.5, 3.0), J, k_d=rng.uniform(0.2, 2.0), gravity=rng.uniform(9.7, 9.9))
    N = _spd(rng, 0.1, 5.0, full)
    KR = v.k_d * N + _spd(rng, 0.5, 40.0, full)  # K_R_bar - k_d N > 0 (eq. 36)
    KR = 0.5 * (KR + KR.T)
    d = DesiredPhysics(rng.uniform(0.2, 4.0), N, _spd(rng, 0.5, 20.0, full), rng.uniform(0.5, 50.0), KR,
                       (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-6.0, 6.0)))
    z = np.array([rng.uniform(-5, 30), *rng.uniform(-3, 3, 3)])
    return v, d, z


def _state(rng: np.random.Generator) -> list[tuple[float, ...]]:
    theta = rng.choice([rng.uniform(-1.3, 1.3), rng.uniform(1.38, 1.5) * rng.choice([-1, 1])])  # guard band too
    psi = rng.uniform(-12.0, 12.0)  # yaw errors beyond +-pi: the wrap
    return [tuple(rng.uniform(-5, 5, 3)), tuple(rng.uniform(-3, 3, 3)),
            (rng.uniform(-1.2, 1.2), float(theta), psi), tuple(rng.uniform(-4, 4, 3)),
            tuple(rng.uniform(-20, 20, 3)), tuple(rng.uniform(-2, 2, 3))]


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), full=st.booleans())
def test_batched_law_equals_the_scalar_law(seed, n, full):
    rng = np.random.default_rng(seed)
    cases = [_case(rng, full) for _ in range(n)]
    states = [_state(rng) for _ in range(n)]
    law = BatchLaw([c[0] for c in cases], [c[1] for c in cases], np.array([c[2] for c in cases]))
    assert law.gains_diag is not full
    cols = [np.array([s[g][i] for s in states]) for g in range(6) for i in range(3)]
    out = law.step(*cols)
    assert out.finite.all()
    for i, ((v, d, z), s) in enumerate(zip(cases, states, strict=True)):
        ref = IdaPbcController(v, d).step(*s, z=tuple(z))
        assert bool(out.in_guard[i]) == ref.in_guard
        for name in FIELDS:
            got = getattr(out, name)
            want = getattr(ref, name)
            got_i = [g[i] for g in got] if isinstance(got, tuple) else [got[i]]
            want_i = list(want) if isinstance(want, tuple) else [want]
            for a, b in zip(got_i, want_i, strict=True):
                assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12 * max(1.0, abs(b))), (name, a, b)


def test_a_non_finite_state_is_flagged_not_raised():
    rng = np.random.default_rng(1)
    cases = [_case(rng, False) for _ in range(3)]
    law = BatchLaw([c[0] for c in cases], [c[1] for c in cases], np.array([c[2] for c in cases]))
    cols = [np.zeros(3) for _ in range(18)]
    cols[3] = np.array([0.0, math.nan, 0.0])  # velocity x of case 1
    with np.errstate(invalid="ignore"):
        out = law.step(*cols)
    assert out.finite.tolist() == [True, False, True]


def test_bad_parameters_are_refused_with_the_scalar_rules():
    v = VehicleParams(1.0, (0.025, 0.025, 0.03))
    d = DesiredPhysics(1.0, (5.0, 5.0, 5.0), (1, 1, 1), 1.0, (4.0, 4.0, 4.0))  # K_R_bar - k_d N < 0
    with pytest.raises(ParameterError, match=r"eq\. 36"):
        BatchLaw([v], [d], [[0, 0, 0, 0]])
    ok = DesiredPhysics(1.0, (1, 1, 1), (1, 1, 1), 1.0, (4.0, 4.0, 4.0))
    with pytest.raises(ParameterError, match="z must be"):
        BatchLaw([v], [ok], [[0, 0, math.inf, 0]])
    with pytest.raises(ParameterError, match="one vehicle per desired body"):
        BatchLaw([v, v], [ok], [[0, 0, 0, 0]])
