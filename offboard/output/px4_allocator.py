"""PX4's control allocator as the app must drive it: normalised thrust and torque → motor thrust fractions.

PX4 ≥ 1.14 (``control_allocator``) maps the normalised ``vehicle_torque_setpoint`` (x, y, z in [−1, 1], body FRD)
and ``vehicle_thrust_setpoint`` (z in [−1, 0], body FRD: negative is up) onto motor thrust fractions u_i in
[0, 1] (``actuator_motors``) by a normalised pseudo-inverse of an effectiveness matrix built from its ``CA_ROTOR*``
parameters. The geometry in those parameters is only a shape: PX4's airframes often give unit arm lengths and
a thrust coefficient that is not the rotor's (the SIH quad: positions (±1, ±1), CT 6.5, KM ±0.05), and the
normalisation takes the scale out again. What a normalised torque *does* is therefore fixed by two things:
PX4's mix matrix M (from the parameters, computed here as PX4 computes it) and the physical rotors that turn
u_i into thrust (the vehicle file: T_i = max_thrust · u_i, at the vehicle file's positions and drag-torque
coefficient).

So the app allocates the law's wrench (ρ [N], τ̄ [N m]) onto its own physical rotors first
(:class:`~offboard.output.actuator.ActuatorMixer`, with its priorities when the wrench does not fit), which gives
the thrust fractions f it wants, and sends the normalised controls c that make PX4 output exactly those:
M c = f, c = M⁻¹ f (4 rotors, 4 controls: M is square and invertible for any usable quadrotor). PX4's allocator
then reproduces f (its desaturation has nothing to do while f is in [0, 1]), and the torque asked is the torque
delivered, whatever PX4's parameters say the arms are — as long as the vehicle file describes the real rotors.
``offboard identify --output torque`` measures that last assumption (the torque-to-angular-acceleration gain).

What PX4 computes (``ActuatorEffectivenessRotors::computeEffectivenessMatrix``,
``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` / ``normalizeControlAllocationMatrix``):

* effectiveness column of rotor i, rows (τx, τy, τz, Fx, Fy, Fz): moment = CT (p × a) − CT KM a, thrust = CT a,
  with a the unit rotor axis (``CA_ROTORi_AX/AY/AZ``, upwards (0, 0, −1) for a quadrotor);
* mix = pinv(effectiveness) (n × 6);
* roll and pitch columns divided by sqrt(max(|col0|², |col1|²) / (n / 2)), yaw by the largest element of col2,
  the three force columns by the mean over rotors of the norm of each rotor's force row;
* every element below 1e-3 in magnitude set to zero;
* u = mix · (τx, τy, τz, Fx, Fy, Fz) (no trim on a multirotor).

All matrices are built once (numpy, LAPACK allowed there); the per-cycle conversion is plain float arithmetic in
a fixed order, so it does not depend on the BLAS kernel of the CPU.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from offboard.physics.params import ParameterError

__all__ = ["CA_PARAM_NAMES", "Px4Mix", "Px4RotorGeometry", "ca_param_names"]

CA_PARAM_NAMES = ("PX", "PY", "PZ", "KM", "CT")
"""The per-rotor ``CA_ROTOR<i>_<X>`` parameters the mix is built from (with ``CA_ROTOR_COUNT``)."""

_SMALL = 1e-3  # PX4 zeroes every mix element below this


def ca_param_names(count: int = 4) -> list[str]:
    """The parameter names to read from PX4 for ``count`` rotors (``CA_ROTOR_COUNT`` first)."""
    return ["CA_ROTOR_COUNT"] + [f"CA_ROTOR{i}_{x}" for i in range(count) for x in CA_PARAM_NAMES]


@dataclass(frozen=True)
class Px4RotorGeometry:
    """The rotor geometry of PX4's ``CA_ROTOR*`` parameters (axes upwards, as ``CA_AIRFRAME`` 0 multirotor).

    Parameters
    ----------
    positions : tuple of Vec3
        ``CA_ROTORi_PX/PY/PZ``, body FRD, in PX4's units (often not metres: only the shape matters).
    km : tuple of float
        ``CA_ROTORi_KM``: moment ratio, signed (+ CCW seen from above: its reaction torque on the body is +z).
    ct : tuple of float
        ``CA_ROTORi_CT``: thrust coefficient, > 0.
    """

    positions: tuple[tuple[float, float, float], ...]
    km: tuple[float, ...]
    ct: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.positions)
        if n != 4 or len(self.km) != n or len(self.ct) != n:
            raise ParameterError(f"PX4 reports {n} rotors (CA_ROTOR_COUNT): the torque and motor outputs support "
                                 "quadrotors only (4 rotors, CA_AIRFRAME 0)")
        vals = [v for p in self.positions for v in p] + list(self.km) + list(self.ct)
        if not all(math.isfinite(v) for v in vals):
            raise ParameterError(f"PX4's CA_ROTOR* parameters are not all finite: {self}")
        if min(self.ct) <= 0.0:
            raise ParameterError(f"PX4's CA_ROTORi_CT must all be > 0, got {self.ct}: check the airframe's "
                                 "control allocation (CA_ROTOR*_CT)")

    @classmethod
    def from_params(cls, params: Mapping[str, float | None]) -> Px4RotorGeometry:
        """From the values of :func:`ca_param_names` read over MAVLink.

        Raises
        ------
        ParameterError
            A parameter is missing or the rotor count is not 4; the message names it.
        """
        count = params.get("CA_ROTOR_COUNT")
        if count is None:
            raise ParameterError("PX4 did not answer CA_ROTOR_COUNT: this PX4 has no control allocator (< 1.14) "
                                 "or the parameter read failed; --output torque/motors need PX4 >= 1.14")
        n = round(count)
        if n != 4:
            raise ParameterError(f"PX4 reports CA_ROTOR_COUNT = {n}: the torque and motor outputs support "
                                 "quadrotors only (4 rotors)")
        missing = [f"CA_ROTOR{i}_{x}" for i in range(n) for x in CA_PARAM_NAMES
                   if params.get(f"CA_ROTOR{i}_{x}") is None]
        if missing:
            raise ParameterError(f"PX4 did not answer {', '.join(missing)}: cannot model its allocator")
        g = lambda i, x: float(params[f"CA_ROTOR{i}_{x}"])  # type: ignore[arg-type]  # noqa: E731
        return cls(tuple((g(i, "PX"), g(i, "PY"), g(i, "PZ")) for i in range(n)),
                   tuple(g(i, "KM") for i in range(n)), tuple(g(i, "CT") for i in range(n)))

    def effectiveness(self) -> np.ndarray:
        """PX4's effectiveness matrix (6 × n): rows τx, τy, τz, Fx, Fy, Fz per unit of each actuator."""
        a = np.array([0.0, 0.0, -1.0])
        cols = []
        for p, km, ct in zip(self.positions, self.km, self.ct, strict=True):
            moment = ct * np.cross(np.array(p), a) - ct * km * a
            cols.append(np.concatenate([moment, ct * a]))
        return np.column_stack(cols)

    def mix(self) -> np.ndarray:
        """PX4's normalised mix (n × 6): motor thrust fractions per normalised (τx, τy, τz, Fx, Fy, Fz)."""
        mix = np.linalg.pinv(self.effectiveness())
        n = mix.shape[0]
        rp = math.sqrt(max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1])) / (n / 2.0))
        yaw = float(np.max(mix[:, 2]))
        norms = [float(np.linalg.norm(mix[i, 3:6])) for i in range(n)]
        nz = [v for v in norms if v > np.finfo(np.float32).eps]
        thr = sum(norms) / len(nz) if nz else 1.0
        out = mix.copy()
        if rp > np.finfo(np.float32).eps:
            out[:, 0] /= rp
            out[:, 1] /= rp
        if yaw > np.finfo(np.float32).eps:
            out[:, 2] /= yaw
        if nz:
            out[:, 3:6] /= thr
        out[np.abs(out) < _SMALL] = 0.0
        return out


class Px4Mix:
    """PX4's allocator for one quadrotor, and its inverse: the normalised controls that give wanted fractions.

    Parameters
    ----------
    geometry : Px4RotorGeometry
        PX4's ``CA_ROTOR*`` parameters.
    rotor_positions : sequence of 4 Vec3
        The vehicle file's rotor positions [m], body FRD, in the vehicle file's order.
    rotor_spin : sequence of 4 int
        The vehicle file's spins (+1 CCW seen from above), checked against the signs of PX4's KM.

    Attributes
    ----------
    order : tuple of 4 int
        ``order[k]`` is PX4's actuator index (``CA_ROTOR<order[k]>``, ``actuator_motors.control[order[k]]``) of
        the vehicle file's rotor k, matched by the direction of its position.
    matrix : ndarray (4, 4)
        M: PX4 actuator index × (τx, τy, τz, thrust) — thrust here positive up (PX4's −Fz).

    Raises
    ------
    ParameterError
        The mix is singular, or the vehicle file's rotors cannot be matched one to one with PX4's (the message
        says which).
    """

    def __init__(self, geometry: Px4RotorGeometry, rotor_positions: Sequence[Sequence[float]],
                 rotor_spin: Sequence[int]) -> None:
        full = geometry.mix()
        m = np.column_stack([full[:, 0], full[:, 1], full[:, 2], -full[:, 5]])
        if abs(float(np.linalg.det(m))) < 1e-9:
            raise ParameterError(f"PX4's CA_ROTOR* geometry gives a singular allocation (mix {m.tolist()}): it "
                                 "cannot produce independent roll, pitch, yaw torque and thrust")
        self.geometry = geometry
        self.matrix = m
        inv = np.linalg.inv(m)
        self._inv = tuple(tuple(float(x) for x in row) for row in inv)  # (τx, τy, τz, T) per actuator fraction
        self._m = tuple(tuple(float(x) for x in row) for row in m)
        self.order = _match_rotors(geometry.positions, rotor_positions)
        for k, j in enumerate(self.order):
            if geometry.km[j] != 0.0 and (geometry.km[j] > 0.0) != (rotor_spin[k] > 0):
                raise ParameterError(
                    f"the vehicle file's rotor {k + 1} spins {'CCW' if rotor_spin[k] > 0 else 'CW'} but PX4's "
                    f"CA_ROTOR{j}_KM = {geometry.km[j]:g} says {'CCW' if geometry.km[j] > 0 else 'CW'}: fix the "
                    "vehicle file's [rotors] spin or PX4's CA_ROTOR*_KM")

    def controls(self, fractions: Sequence[float]) -> tuple[float, float, float, float]:
        """Normalised (τx, τy, τz, thrust) — thrust positive up, in [0, 1] — for which PX4 outputs the motor
        thrust ``fractions`` (vehicle-file order, each in [0, 1]).

        Plain float arithmetic in a fixed order (no BLAS)."""
        f = [0.0, 0.0, 0.0, 0.0]
        for k, j in enumerate(self.order):
            f[j] = float(fractions[k])
        inv = self._inv
        return tuple(inv[r][0] * f[0] + inv[r][1] * f[1] + inv[r][2] * f[2] + inv[r][3] * f[3]  # type: ignore[return-value]
                     for r in range(4))

    def fractions(self, controls: Sequence[float]) -> tuple[float, float, float, float]:
        """What PX4's mix outputs for normalised (τx, τy, τz, thrust up), in the vehicle file's rotor order
        (before PX4's clipping to [0, 1])."""
        m = self._m
        c0, c1, c2, c3 = (float(v) for v in controls)
        u = [m[j][0] * c0 + m[j][1] * c1 + m[j][2] * c2 + m[j][3] * c3 for j in range(4)]
        return tuple(u[j] for j in self.order)  # type: ignore[return-value]

    def px4_order(self, fractions: Sequence[float]) -> tuple[float, float, float, float]:
        """The vehicle file's per-rotor values in PX4's actuator order (``actuator_motors.control[0:4]``)."""
        out = [0.0, 0.0, 0.0, 0.0]
        for k, j in enumerate(self.order):
            out[j] = float(fractions[k])
        return tuple(out)  # type: ignore[return-value]


def _match_rotors(px4: Sequence[Sequence[float]], mine: Sequence[Sequence[float]]) -> tuple[int, ...]:
    """For each of the vehicle file's rotors, PX4's rotor in the same direction from the CoG (within 10°)."""
    def direction(p: Sequence[float]) -> float:
        return math.atan2(float(p[1]), float(p[0]))

    order: list[int] = []
    for k, p in enumerate(mine):
        a = direction(p)
        best = min(range(len(px4)), key=lambda j: abs(math.remainder(direction(px4[j]) - a, math.tau)))
        err = abs(math.remainder(direction(px4[best]) - a, math.tau))
        if err > math.radians(10.0) or best in order:
            raise ParameterError(
                f"the vehicle file's rotor {k + 1} at {tuple(p)} m has no match in PX4's CA_ROTOR* geometry "
                f"{[tuple(q) for q in px4]} (directions from the CoG must agree within 10 deg, one to one): the "
                "vehicle file must describe the airframe PX4 is configured for")
        order.append(best)
    return tuple(order)
