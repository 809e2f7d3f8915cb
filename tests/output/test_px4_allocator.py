"""PX4's allocator model (offboard/output/px4_allocator.py): the mix PX4 computes from its CA_ROTOR* parameters,
and the inverse that makes PX4 output the fractions the app wants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.output.px4_allocator import Px4Mix, Px4RotorGeometry, ca_param_names
from offboard.physics.params import ParameterError

# PX4 main 02e73e3b, SIH quad X (airframe 10040), read over MAVLink: unit arms, KM ±0.05, CT 6.5
SIH_POS = ((1.0, 1.0, 0.0), (-1.0, -1.0, 0.0), (1.0, -1.0, 0.0), (-1.0, 1.0, 0.0))
SIH_KM = (0.05, 0.05, -0.05, -0.05)


def sih_params(**over: float) -> dict[str, float]:
    p: dict[str, float] = {"CA_ROTOR_COUNT": 4.0}
    for i in range(4):
        p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"], p[f"CA_ROTOR{i}_PZ"] = SIH_POS[i]
        p[f"CA_ROTOR{i}_KM"] = SIH_KM[i]
        p[f"CA_ROTOR{i}_CT"] = 6.5
    p.update(over)
    return p


QUAD = load_airframe(config_dir() / "vehicles" / "quad_x.toml")


def test_parameter_names_are_count_then_five_per_rotor():
    names = ca_param_names()
    assert names[0] == "CA_ROTOR_COUNT" and len(names) == 21
    assert names[1:6] == ["CA_ROTOR0_PX", "CA_ROTOR0_PY", "CA_ROTOR0_PZ", "CA_ROTOR0_KM", "CA_ROTOR0_CT"]


def test_sih_mix_is_pxs_normalised_quad_x():
    """By hand from PX4's code: pinv of the effectiveness, roll/pitch columns scaled to norm sqrt(n/2) = sqrt(2)
    (entries 1/sqrt(2)), yaw to a largest entry of 1, thrust so that each rotor's force row has norm 1."""
    mix = Px4RotorGeometry.from_params(sih_params()).mix()
    h = 1.0 / math.sqrt(2.0)
    want = np.array([[-h, h, 1.0, 0.0, 0.0, -1.0],
                     [h, -h, 1.0, 0.0, 0.0, -1.0],
                     [h, h, -1.0, 0.0, 0.0, -1.0],
                     [-h, -h, -1.0, 0.0, 0.0, -1.0]])
    assert np.allclose(mix, want, atol=1e-12)


def test_the_mix_does_not_depend_on_the_parameters_scale():
    """PX4's normalisation takes the arm length and CT out: only the shape matters."""
    a = Px4RotorGeometry.from_params(sih_params()).mix()
    arms = {f"CA_ROTOR{i}_{x}": v * 0.2 for i in range(4) for x, v in (("PX", SIH_POS[i][0]), ("PY", SIH_POS[i][1]))}
    scaled = sih_params(**arms, **{f"CA_ROTOR{i}_CT": 3.0 for i in range(4)})
    b = Px4RotorGeometry.from_params(scaled).mix()
    assert np.allclose(a, b, atol=1e-12)


@given(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4))
def test_the_controls_make_px4_output_the_wanted_fractions(f):
    mix = Px4Mix(Px4RotorGeometry.from_params(sih_params()), QUAD.rotor_positions, QUAD.rotor_spin)
    c = mix.controls(f)
    assert all(math.isfinite(v) for v in c)
    assert np.allclose(mix.fractions(c), f, atol=1e-12)


def test_rotors_are_matched_by_direction_not_by_index():
    """A vehicle file listing the rotors in another order is mapped onto PX4's indices by where they are."""
    perm = (2, 0, 3, 1)
    pos = tuple(QUAD.rotor_positions[i] for i in perm)
    spin = tuple(QUAD.rotor_spin[i] for i in perm)
    mix = Px4Mix(Px4RotorGeometry.from_params(sih_params()), pos, spin)
    assert mix.order == perm
    assert mix.px4_order((0.1, 0.2, 0.3, 0.4)) == (0.2, 0.4, 0.1, 0.3)


def test_a_spin_that_disagrees_with_km_is_refused_with_the_fix():
    spin = (-1, 1, 1, -1)
    with pytest.raises(ParameterError, match=r"rotor 1 spins CW but PX4's CA_ROTOR0_KM = 0.05 says CCW"):
        Px4Mix(Px4RotorGeometry.from_params(sih_params()), QUAD.rotor_positions, spin)


def test_rotors_in_other_places_are_refused():
    hexa_like = ((0.2, 0.0, 0.0), (-0.2, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, -0.2, 0.0))
    with pytest.raises(ParameterError, match="no match in PX4's CA_ROTOR"):
        Px4Mix(Px4RotorGeometry.from_params(sih_params()), hexa_like, QUAD.rotor_spin)


@pytest.mark.parametrize(("params", "match"), [
    ({"CA_ROTOR_COUNT": None}, "did not answer CA_ROTOR_COUNT"),
    ({"CA_ROTOR_COUNT": 6.0}, "CA_ROTOR_COUNT = 6"),
    ({"CA_ROTOR2_KM": None}, "did not answer CA_ROTOR2_KM"),
    ({"CA_ROTOR1_CT": 0.0}, "CA_ROTORi_CT must all be > 0"),
    ({"CA_ROTOR0_PX": math.nan}, "not all finite"),
])
def test_bad_parameters_are_refused_by_name(params, match):
    with pytest.raises(ParameterError, match=match):
        Px4RotorGeometry.from_params(sih_params(**params))


def test_a_singular_geometry_is_refused():
    flat = {f"CA_ROTOR{i}_PY": 0.0 for i in range(4)}  # every rotor on the x axis: no roll authority
    with pytest.raises(ParameterError, match="singular"):
        Px4Mix(Px4RotorGeometry.from_params(sih_params(**flat)), QUAD.rotor_positions, QUAD.rotor_spin)
