"""PX4's control allocation of a multirotor, as its ``control_allocator`` builds it from the ``CA_ROTOR*``
parameters: the effectiveness matrix of ``ActuatorEffectivenessRotors`` (per rotor i, with thrust axis
a = (0, 0, -1) body FRD, position p_i [m], thrust coefficient CT_i and moment ratio KM_i: moment
CT_i (p_i × a) − CT_i KM_i a, force CT_i a), its pseudo-inverse (``ControlAllocationPseudoInverse``) and
``normalizeControlAllocationMatrix``: roll and pitch scaled alike by max over the two of
sqrt(‖column‖² / (non-zero entries / 2)), yaw by the column's maximum, thrust by the mean of its non-zero
magnitudes; entries below 1e-3 set to zero.

The result is the normalised mix: motor command u_i = Σ_j mix_ij c_j for the normalised torque (c_0..c_2,
``vehicle_torque_setpoint.xyz``, body FRD) and thrust (c_5 = ``vehicle_thrust_setpoint.xyz[2]``, negative up).
:func:`px4_mixer` hands it to the emulator's :class:`~sim.autopilot.control.Mixer` (its saturation, then the
motor model) as columns (roll, pitch, yaw, collective T = −thrust z).

:func:`rotor_params` derives the ``CA_ROTOR*`` values from a vehicle file (positions, KM = spin × torque
coefficient, CT = max thrust per rotor), so that the allocation is exact for the emulated airframe: with these
values :func:`px4_mixer` gives the airframe's own mixer columns. The real SIH build's values (PX4 main 02e73e3b
SITL, airframe 10040, read over MAVLink on 2026-12-24) are rotors at (±1, ±1, 0) m, KM ±0.05, CT 6.5, CA_METHOD 2
(sequential desaturation), beside SIH_T_MAX 5.0 N, SIH_Q_MAX 0.1 N m, SIH_L_ROLL = SIH_L_PITCH 0.2 m: the same
normalised allocation as the emulator's for that airframe (only the shape survives the normalisation;
tests/sim/test_autopilot_allocation.py). The saturation is the emulator's mixer's, not PX4's sequential
desaturation: the two agree while no motor saturates."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from offboard.config.airframe import Airframe
from sim.autopilot.control import Mixer

__all__ = ["normalized_mix", "px4_mixer", "rotor_params"]

_FIELDS = ("PX", "PY", "PZ", "KM", "CT")


def rotor_params(airframe: Airframe) -> dict[str, float]:
    """``CA_ROTOR_COUNT`` and ``CA_ROTOR<i>_PX/PY/PZ`` [m, body FRD], ``_KM`` [m, +CCW], ``_CT`` [N] of ``airframe``."""
    out: dict[str, float] = {"CA_ROTOR_COUNT": float(len(airframe.rotor_positions))}
    for i, ((x, y, z), s) in enumerate(zip(airframe.rotor_positions, airframe.rotor_spin, strict=True)):
        out.update({f"CA_ROTOR{i}_PX": float(x), f"CA_ROTOR{i}_PY": float(y), f"CA_ROTOR{i}_PZ": float(z),
                    f"CA_ROTOR{i}_KM": float(s) * airframe.torque_coefficient,
                    f"CA_ROTOR{i}_CT": airframe.max_thrust})
    return out


def normalized_mix(params: Mapping[str, float]) -> np.ndarray:
    """PX4's normalised mix (motors × [Mx, My, Mz, Fx, Fy, Fz]) from the ``CA_ROTOR*`` values in ``params``.

    Raises
    ------
    ValueError
        A rotor count other than 4, a missing or non-finite value, or a geometry that cannot produce roll,
        pitch, yaw and thrust (the message says which).
    """
    n = int(params["CA_ROTOR_COUNT"])
    if n != 4:
        raise ValueError(f"CA_ROTOR_COUNT is {n}: the emulator flies quadrotors only (set it to 4)")
    B = np.zeros((6, n))
    a = np.array([0.0, 0.0, -1.0])
    for i in range(n):
        vals = [params.get(f"CA_ROTOR{i}_{f}", math.nan) for f in _FIELDS]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"CA_ROTOR{i}_PX/PY/PZ/KM/CT must all be finite, got {vals}")
        px, py, pz, km, ct = vals
        p = np.array([px, py, pz])
        B[0:3, i] = ct * np.cross(p, a) - ct * km * a
        B[3:6, i] = ct * a
    mix = np.linalg.pinv(B)
    if not np.all(np.isfinite(mix)):
        raise ValueError("CA_ROTOR* give a non-finite allocation; check the rotor positions and coefficients")
    scale = np.ones(6)
    nz_roll = int(np.sum(np.abs(mix[:, 0]) > 1e-3))
    nz_pitch = int(np.sum(np.abs(mix[:, 1]) > 1e-3))
    roll = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (nz_roll / 2.0)) if nz_roll else 1.0
    pitch = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (nz_pitch / 2.0)) if nz_pitch else 1.0
    scale[0] = scale[1] = max(roll, pitch)
    scale[2] = float(np.max(mix[:, 2]))
    for axis in range(3, 6):
        mags = np.abs(mix[:, axis])
        nz = int(np.sum(mags > np.finfo(np.float32).eps))
        scale[axis] = float(np.sum(mags)) / nz if nz else scale[5]
    if not all(math.isfinite(v) and v > 0.0 for v in scale[[0, 1, 2, 5]]):
        raise ValueError(f"CA_ROTOR* give no roll, pitch, yaw or thrust authority (scales {scale.tolist()}); "
                         "check the rotor positions and KM")
    out = np.where(np.abs(mix) < 1e-3, 0.0, mix / scale)
    return out


def px4_mixer(params: Mapping[str, float], thrust_model_factor: float) -> Mixer:
    """The emulator's :class:`Mixer` over PX4's normalised mix of ``params`` (see the module docstring)."""
    mix = normalized_mix(params)
    return Mixer.from_columns(np.column_stack([mix[:, 0], mix[:, 1], mix[:, 2], -mix[:, 5]]), thrust_model_factor)
