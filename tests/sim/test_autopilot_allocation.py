"""PX4's control allocation from CA_ROTOR* (sim/autopilot/allocation.py): exact for the vehicle file it is
derived from, the same shape from PX4 SIH's own CA_ROTOR* values, the right motors for a roll torque, and a clear
refusal of what PX4's allocator could not use."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from sim.autopilot.allocation import normalized_mix, px4_mixer, rotor_params
from sim.autopilot.control import Mixer
from sim.emulator.config import EmulatorConfig
from sim.emulator.emulator import Emulator

VEHICLES = ("quad_x.toml", "px4_sih_quad.toml")


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_the_allocation_from_the_vehicle_files_ca_rotor_values_is_its_own_mixer(vehicle: str) -> None:
    af = load_airframe(config_dir() / "vehicles" / vehicle)
    np.testing.assert_allclose(px4_mixer(rotor_params(af), af.thrust_model_factor).columns, Mixer(af).columns,
                               atol=1e-12)


def test_px4_sihs_own_ca_rotor_values_give_the_same_normalised_allocation() -> None:
    # PX4 main SIH quad X (airframe 10040): rotors at (+-1, +-1) m, KM +-0.05, CT 6.5, in PX4's order
    sih = {"CA_ROTOR_COUNT": 4.0}
    for i, (x, y, km) in enumerate(((1, 1, 0.05), (-1, -1, 0.05), (1, -1, -0.05), (-1, 1, -0.05))):
        sih.update({f"CA_ROTOR{i}_PX": x, f"CA_ROTOR{i}_PY": y, f"CA_ROTOR{i}_PZ": 0.0, f"CA_ROTOR{i}_KM": km,
                    f"CA_ROTOR{i}_CT": 6.5})
    af = load_airframe(config_dir() / "vehicles" / "px4_sih_quad.toml")
    np.testing.assert_allclose(px4_mixer(sih, 0.0).columns, Mixer(af).columns, atol=1e-12)
    mix = normalized_mix(sih)
    assert np.all(mix[:, 3:5] == 0.0) and np.allclose(mix[:, 5], -1.0)  # no lateral thrust; thrust z: -1 each


def test_a_positive_roll_torque_raises_the_left_rotors() -> None:
    af = load_airframe(config_dir() / "vehicles" / "quad_x.toml")
    x, _ = px4_mixer(rotor_params(af), 0.0).mix(0.1, 0.0, 0.0, 0.5)
    for (_, y, _), u in zip(af.rotor_positions, x, strict=True):
        assert (u > 0.5) == (y < 0.0), (y, u)  # body FRD: +x roll lifts the left (-y) side


def test_unusable_ca_rotor_values_are_refused_with_the_reason() -> None:
    af = load_airframe(config_dir() / "vehicles" / "quad_x.toml")
    p = rotor_params(af)
    with pytest.raises(ValueError, match="CA_ROTOR_COUNT"):
        normalized_mix({**p, "CA_ROTOR_COUNT": 6.0})
    with pytest.raises(ValueError, match="yaw"):
        normalized_mix({**p, **{f"CA_ROTOR{i}_KM": 0.0 for i in range(4)}})


def test_px4_main_lists_ca_rotor_parameters_and_follows_them() -> None:
    emu = Emulator(EmulatorConfig(px4_version="main", gcs=None, ideal=True))
    ap = emu.ap
    assert ap.params["CA_ROTOR0_PX"] == pytest.approx(load_airframe(emu.cfg.vehicle).rotor_positions[0][0])
    before = ap.allocation().columns.copy()  # type: ignore[attr-defined]
    assert ap.params.set("CA_ROTOR0_PX", 0.3) is None
    assert not np.allclose(ap.allocation().columns, before)  # type: ignore[attr-defined]
    assert "CA_ROTOR0_PX" not in Emulator(EmulatorConfig(gcs=None, ideal=True)).ap.params  # 1.15: unchanged
