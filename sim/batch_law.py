"""The IDA-PBC law of :mod:`offboard.physics.idapbc` evaluated for many cases at once (numpy, vectorised over cases).

:class:`BatchLaw` holds one (vehicle, desired body, z) per case and evaluates, for an array of states (one per
case), exactly the closed form of :meth:`offboard.physics.idapbc.IdaPbcController._law`: the same expressions in
the same order, so each case's result equals the scalar law's to the rounding of numpy's sin/cos/atan2 against
:mod:`math`'s (tests/sim/test_batch_law.py holds them equal to 1e-12 over random parameters, states and wrenches).
It is a second implementation because the scalar law must stay plain-float code (``controller_step_us``): one
numpy operation costs about as much as the whole scalar step, so the batch pays off from a few dozen cases on.

Frames and units as the scalar law: position and velocity world NED [m, m/s]; η = (φ, θ, ψ) ZYX [rad]; body rates
FRD [rad/s]; f_e world NED [N]; τ_e body FRD [N m]; z = (z_ρ [N], z_τ [rad/s²] × 3); ρ [N] along −z_b; τ̄ [N m]
body FRD. Every array argument is of shape (n_cases,).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams, check_compatible

__all__ = ["BatchLaw", "BatchOutput"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi


class BatchOutput(NamedTuple):
    """The law's output for every case (each field an (n_cases,) array; see
    :class:`offboard.physics.idapbc.ControlOutput` for the meaning and units), plus ``finite``: False where the
    scalar law would have refused the result (it raises :class:`~offboard.physics.idapbc.ControllerInputError`)."""

    thrust: np.ndarray
    torque: tuple[np.ndarray, np.ndarray, np.ndarray]
    tau: tuple[np.ndarray, np.ndarray, np.ndarray]
    euler_rates: tuple[np.ndarray, np.ndarray, np.ndarray]
    hamiltonian: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    power_z: np.ndarray
    power_ext: np.ndarray
    dissipation: np.ndarray
    in_guard: np.ndarray
    finite: np.ndarray


def _is_diagonal(m: np.ndarray) -> bool:
    """True when every case's 3×3 matrix (shape (3, 3, n)) is diagonal."""
    off = m.copy()
    for i in range(3):
        off[i, i] = 0.0
    return not np.any(off)


class BatchLaw:
    """The law for ``n`` cases: one vehicle, desired body and z per case.

    Parameters
    ----------
    vehicles : sequence of VehicleParams
        The real quadrotor of each case (m [kg], J [kg m²] body FRD, k_d [1/s], g [m/s²]).
    desired : sequence of DesiredPhysics
        The desired body of each case; each must satisfy :func:`~offboard.physics.params.check_compatible`.
    z : (n, 4) array-like
        The constant high-level input (z_ρ [N], z_τ [rad/s²] × 3) of each case.
    pitch_guard : float
        Half-width [rad] of the guard band around θ = ±π/2 (Remark 2), as the scalar law's.

    Raises
    ------
    ParameterError
        For mismatched lengths, a desired body incompatible with its vehicle (eq. 36), a non-finite z or a bad
        ``pitch_guard``.
    """

    def __init__(self, vehicles: Sequence[VehicleParams], desired: Sequence[DesiredPhysics],
                 z: Sequence[Sequence[float]] | np.ndarray, pitch_guard: float = 0.2) -> None:
        n = len(desired)
        if len(vehicles) != n or n == 0:
            raise ParameterError(f"BatchLaw needs one vehicle per desired body and at least one case, got "
                                 f"{len(vehicles)} vehicles for {n} desired bodies")
        if not (isinstance(pitch_guard, int | float) and 0.0 < pitch_guard <= 0.5):
            raise ParameterError(f"pitch_guard must be in (0, 0.5] rad, got {pitch_guard!r}")
        zz = np.asarray(z, dtype=float)
        if zz.shape != (n, 4) or not np.all(np.isfinite(zz)):
            raise ParameterError(f"z must be an ({n}, 4) array of finite numbers (z_rho [N], z_tau [rad/s^2] x 3), "
                                 f"got shape {zz.shape}")
        self.n = n
        self.theta_max = 0.5 * _PI - float(pitch_guard)
        eye = np.eye(3)
        NK = np.empty((3, 3, n))
        ND = np.empty((3, 3, n))
        NI = np.empty((3, 3, n))
        Nm = np.empty((3, 3, n))
        KP = np.empty((3, 3, n))
        KR = np.empty((3, 3, n))
        J = np.empty((3, 3, n))
        for i, (v, d) in enumerate(zip(vehicles, desired, strict=True)):
            check_compatible(v, d)
            # The same numpy calls as IdaPbcController.set_desired, case by case: the same gains to the bit.
            N = np.array(d.inertia)
            Ninv = np.linalg.inv(N)
            K = np.array(d.stiffness)
            R = np.array(d.damping_rot)
            NK[:, :, i] = Ninv @ K
            ND[:, :, i] = Ninv @ R - v.k_d * eye
            NI[:, :, i] = Ninv - eye
            Nm[:, :, i] = N
            KP[:, :, i] = K
            KR[:, :, i] = R
            J[:, :, i] = np.array(v.inertia)
        self.NK, self.ND, self.NI, self.Nm, self.KP, self.KR, self.J = NK, ND, NI, Nm, KP, KR, J
        self.J_diag = _is_diagonal(J)
        # All gains diagonal (the usual desired body): the off-diagonal products are exact zeros in the scalar law
        # (x + 0.0 * y == x), so they are skipped here.
        self.gains_diag = all(_is_diagonal(m) for m in (NK, ND, NI, Nm, KP, KR))
        self.mass = np.array([v.mass for v in vehicles])
        self.gravity = np.array([v.gravity for v in vehicles])
        self.k_d = np.array([v.k_d for v in vehicles])
        md = np.array([d.mass for d in desired])
        self.desired_mass = md
        self.damping_thrust = np.array([d.damping_thrust for d in desired])
        self.rm = self.mass / md  # m / m_d
        self.kT = self.damping_thrust * self.mass / md  # k_T_bar m / m_d
        self.attitude = np.array([d.attitude for d in desired]).T.copy()  # (3, n): η* [rad]
        self.z = zz.T.copy()  # (4, n)

    def step(self, x0: np.ndarray, x1: np.ndarray, x2: np.ndarray,
             v0: np.ndarray, v1: np.ndarray, v2: np.ndarray,
             phi: np.ndarray, theta: np.ndarray, psi: np.ndarray,
             p: np.ndarray, q: np.ndarray, r: np.ndarray,
             fe0: np.ndarray, fe1: np.ndarray, fe2: np.ndarray,
             te0: np.ndarray, te1: np.ndarray, te2: np.ndarray) -> BatchOutput:
        """Evaluate the law for one state per case (see the module docstring for frames and units).

        Returns
        -------
        BatchOutput
            Where ``finite`` is False the scalar law refuses the result; the other fields are then meaningless.
        """
        zr, z0, z1, z2 = self.z
        g = self.gravity
        rm, kT = self.rm, self.kT
        sin, cos = np.sin, np.cos

        tm = self.theta_max
        in_guard = np.abs(theta) > tm
        sf = sin(phi)
        cf = cos(phi)
        st = sin(theta)
        ct = cos(theta)
        sp = sin(psi)
        cp = cos(psi)
        if in_guard.any():
            theta_t = np.clip(theta, -tm, tm)
            stt = np.where(in_guard, sin(theta_t), st)
            ctt = np.where(in_guard, cos(theta_t), ct)
        else:
            stt, ctt = st, ct
        ict = 1.0 / ctt
        tt = stt * ict

        sq = sf * q + cf * r
        ed0 = p + sq * tt
        ed1 = cf * q - sf * r
        ed2 = sq * ict

        b0 = cf * st * cp + sf * sp
        b1 = cf * st * sp - sf * cp
        b2 = cf * ct
        bv = b0 * v0 + b1 * v1 + b2 * v2
        bf = b0 * fe0 + b1 * fe1 + b2 * fe2
        rho = kT * bv - (rm - 1.0) * bf + zr

        des = self.attitude
        e0 = phi - des[0]
        e1 = theta - des[1]
        e2 = psi - des[2]
        out = ~((e2 > -_PI) & (e2 <= _PI))
        if out.any():
            w = np.fmod(e2 + _PI, _TWO_PI)
            w = np.where(w <= 0.0, w + _TWO_PI, w) - _PI
            e2 = np.where(out, w, e2)

        NK, ND, NI = self.NK, self.ND, self.NI
        if self.gains_diag:
            return self._diag_tail(x0, x1, x2, v0, v1, v2, p, q, r, fe0, fe1, fe2, te0, te1, te2, rho, bv, bf,
                                   e0, e1, e2, ed0, ed1, ed2, sf, cf, stt, ctt, ict, tt, in_guard)
        t0 = (-(NK[0, 0] * e0 + NK[0, 1] * e1 + NK[0, 2] * e2) - (ND[0, 0] * ed0 + ND[0, 1] * ed1 + ND[0, 2] * ed2)
              + (NI[0, 0] * te0 + NI[0, 1] * te1 + NI[0, 2] * te2) + z0)
        t1 = (-(NK[1, 0] * e0 + NK[1, 1] * e1 + NK[1, 2] * e2) - (ND[1, 0] * ed0 + ND[1, 1] * ed1 + ND[1, 2] * ed2)
              + (NI[1, 0] * te0 + NI[1, 1] * te1 + NI[1, 2] * te2) + z1)
        t2 = (-(NK[2, 0] * e0 + NK[2, 1] * e1 + NK[2, 2] * e2) - (ND[2, 0] * ed0 + ND[2, 1] * ed1 + ND[2, 2] * ed2)
              + (NI[2, 0] * te0 + NI[2, 1] * te1 + NI[2, 2] * te2) + z2)

        tq0, tq1, tq2 = self._body_torque(t0, t1, t2, te0, te1, te2, ed0, ed1, ed2, p, q, r, sf, cf, stt, ctt, ict,
                                          tt)

        Nm, KP, KR = self.Nm, self.KP, self.KR
        Ned0 = Nm[0, 0] * ed0 + Nm[0, 1] * ed1 + Nm[0, 2] * ed2
        Ned1 = Nm[1, 0] * ed0 + Nm[1, 1] * ed1 + Nm[1, 2] * ed2
        Ned2 = Nm[2, 0] * ed0 + Nm[2, 1] * ed1 + Nm[2, 2] * ed2
        md = self.desired_mass
        kinetic = 0.5 * (md * (v0 * v0 + v1 * v1 + v2 * v2) + ed0 * Ned0 + ed1 * Ned1 + ed2 * Ned2)
        potential = -md * g * x2 + 0.5 * (
            e0 * (KP[0, 0] * e0 + KP[0, 1] * e1 + KP[0, 2] * e2)
            + e1 * (KP[1, 0] * e0 + KP[1, 1] * e1 + KP[1, 2] * e2)
            + e2 * (KP[2, 0] * e0 + KP[2, 1] * e1 + KP[2, 2] * e2)
        )
        power_z = -zr * bv / rm + z0 * Ned0 + z1 * Ned1 + z2 * Ned2
        fv = fe0 * v0 + fe1 * v1 + fe2 * v2
        bfbv = bf * bv
        power_ext = bfbv + (fv - bfbv) / rm + te0 * ed0 + te1 * ed1 + te2 * ed2
        dissipation = self.damping_thrust * bv * bv + (
            ed0 * (KR[0, 0] * ed0 + KR[0, 1] * ed1 + KR[0, 2] * ed2)
            + ed1 * (KR[1, 0] * ed0 + KR[1, 1] * ed1 + KR[1, 2] * ed2)
            + ed2 * (KR[2, 0] * ed0 + KR[2, 1] * ed1 + KR[2, 2] * ed2)
        )
        hamiltonian = kinetic + potential
        with np.errstate(invalid="ignore", over="ignore"):
            finite = np.isfinite(rho) & np.isfinite(tq0 + tq1 + tq2) & np.isfinite(
                hamiltonian + power_ext + power_z + x0 + x1)
        return BatchOutput(rho, (tq0, tq1, tq2), (t0, t1, t2), (ed0, ed1, ed2), hamiltonian, kinetic, potential,
                           power_z, power_ext, dissipation, in_guard, finite)

    def _body_torque(self, t0: np.ndarray, t1: np.ndarray, t2: np.ndarray, te0: np.ndarray, te1: np.ndarray,
                     te2: np.ndarray, ed0: np.ndarray, ed1: np.ndarray, ed2: np.ndarray, p: np.ndarray,
                     q: np.ndarray, r: np.ndarray, sf: np.ndarray, cf: np.ndarray, stt: np.ndarray, ctt: np.ndarray,
                     ict: np.ndarray, tt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The body torque [N m] (FRD) that realises the law's τ = (t0, t1, t2) on the real body: the Euler-rate
        dynamics mapped through W(η) and J, with the external torque te and the precompensation k_d (shared by
        :meth:`step` and :meth:`_diag_tail`)."""
        kd = self.k_d
        sec2 = ict * ict
        tw0 = (cf * ed0 * tt + sf * ed1 * sec2) * q + (-sf * ed0 * tt + cf * ed1 * sec2) * r
        tw1 = -sf * ed0 * q - cf * ed0 * r
        tw2 = (cf * ed0 * ict + sf * stt * ed1 * sec2) * q + (-sf * ed0 * ict + cf * stt * ed1 * sec2) * r
        a0 = t0 + te0 - kd * ed0 - tw0
        a1 = t1 + te1 - kd * ed1 - tw1
        a2 = t2 + te2 - kd * ed2 - tw2
        w0 = a0 - stt * a2
        w1 = cf * a1 + sf * ctt * a2
        w2 = -sf * a1 + cf * ctt * a2
        J = self.J
        if self.J_diag:
            j0, j1, j2 = J[0, 0], J[1, 1], J[2, 2]
            Jw0, Jw1, Jw2 = j0 * w0, j1 * w1, j2 * w2
            h0, h1, h2 = j0 * p, j1 * q, j2 * r
        else:
            Jw0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
            Jw1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
            Jw2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
            h0 = J[0, 0] * p + J[0, 1] * q + J[0, 2] * r
            h1 = J[1, 0] * p + J[1, 1] * q + J[1, 2] * r
            h2 = J[2, 0] * p + J[2, 1] * q + J[2, 2] * r
        tq0 = Jw0 + q * h2 - r * h1 - te0
        tq1 = Jw1 + r * h0 - p * h2 - te1
        tq2 = Jw2 + p * h1 - q * h0 - te2
        return tq0, tq1, tq2

    def _diag_tail(self, x0: np.ndarray, x1: np.ndarray, x2: np.ndarray, v0: np.ndarray, v1: np.ndarray,
                   v2: np.ndarray, p: np.ndarray, q: np.ndarray, r: np.ndarray, fe0: np.ndarray, fe1: np.ndarray,
                   fe2: np.ndarray, te0: np.ndarray, te1: np.ndarray, te2: np.ndarray, rho: np.ndarray,
                   bv: np.ndarray, bf: np.ndarray, e0: np.ndarray, e1: np.ndarray, e2: np.ndarray,
                   ed0: np.ndarray, ed1: np.ndarray, ed2: np.ndarray, sf: np.ndarray, cf: np.ndarray,
                   stt: np.ndarray, ctt: np.ndarray, ict: np.ndarray, tt: np.ndarray, in_guard: np.ndarray,
                   ) -> BatchOutput:
        """:meth:`step` from τ on, for diagonal gains N, K_P, K̄_R (the off-diagonal terms dropped)."""
        zr, z0, z1, z2 = self.z
        g = self.gravity
        rm = self.rm
        NK, ND, NI = self.NK, self.ND, self.NI
        t0 = -(NK[0, 0] * e0) - (ND[0, 0] * ed0) + (NI[0, 0] * te0) + z0
        t1 = -(NK[1, 1] * e1) - (ND[1, 1] * ed1) + (NI[1, 1] * te1) + z1
        t2 = -(NK[2, 2] * e2) - (ND[2, 2] * ed2) + (NI[2, 2] * te2) + z2

        tq0, tq1, tq2 = self._body_torque(t0, t1, t2, te0, te1, te2, ed0, ed1, ed2, p, q, r, sf, cf, stt, ctt, ict,
                                          tt)

        Nm, KP, KR = self.Nm, self.KP, self.KR
        Ned0 = Nm[0, 0] * ed0
        Ned1 = Nm[1, 1] * ed1
        Ned2 = Nm[2, 2] * ed2
        md = self.desired_mass
        kinetic = 0.5 * (md * (v0 * v0 + v1 * v1 + v2 * v2) + ed0 * Ned0 + ed1 * Ned1 + ed2 * Ned2)
        potential = -md * g * x2 + 0.5 * (e0 * (KP[0, 0] * e0) + e1 * (KP[1, 1] * e1) + e2 * (KP[2, 2] * e2))
        power_z = -zr * bv / rm + z0 * Ned0 + z1 * Ned1 + z2 * Ned2
        fv = fe0 * v0 + fe1 * v1 + fe2 * v2
        bfbv = bf * bv
        power_ext = bfbv + (fv - bfbv) / rm + te0 * ed0 + te1 * ed1 + te2 * ed2
        dissipation = self.damping_thrust * bv * bv + (
            ed0 * (KR[0, 0] * ed0) + ed1 * (KR[1, 1] * ed1) + ed2 * (KR[2, 2] * ed2))
        hamiltonian = kinetic + potential
        with np.errstate(invalid="ignore", over="ignore"):
            finite = np.isfinite(rho) & np.isfinite(tq0 + tq1 + tq2) & np.isfinite(
                hamiltonian + power_ext + power_z + x0 + x1)
        return BatchOutput(rho, (tq0, tq1, tq2), (t0, t1, t2), (ed0, ed1, ed2), hamiltonian, kinetic, potential,
                           power_z, power_ext, dissipation, in_guard, finite)
