"""The IDA-PBC law of Yüksel et al. (ICRA 2014) that reshapes a quadrotor's mass, inertia, potential and damping.

One :meth:`IdaPbcController.step` evaluates, for one state:

* the total energy shaping input (29) with the potential (28) and the rotational potential (42);
* the damping injection (32) with the gains (36);
* the external-wrench compensation (38) plus the high-level input z;
* their sum u = (ρ, τ) of (40);
* the precompensation (8) with Q of eq. (9) *corrected* (``Q = −Ṫ T⁻¹ + T J⁻¹ S(ω) J T⁻¹``, docs/conventions.md item 1),
  which turns the generalised torque τ into the body torque τ̄ applied to the rigid body (6).

Closed-form reduction (exact, no approximation)
------------------------------------------------
With ``G⁺ = Gᵀ`` (``|G₁| = 1``), ``V_d`` of (28), and (36), the matrices of (40) collapse to

* ``ρ = k̄_T (m/m_d) (R e₃)·ẋ + (m/m_d − 1) G₁·f_e + z_ρ``  with ``G₁ = −R e₃``,
* ``τ = −N⁻¹K_P e_η − (N⁻¹K̄_R − k_d I) η̇ + (N⁻¹ − I) τ_e + z_τ``,

and (8) with (9) is ``τ̄ = J T⁻¹ (a − Ṫ ω) + ω × Jω − τ_e`` where ``a = −k_d η̇ + τ + τ_e`` is the
Euler-angle acceleration that (10) prescribes. The test suite checks this against a literal matrix
implementation of the printed equations.

Frames and units: position x and velocity ẋ in world NED [m, m/s]; η = (φ, θ, ψ) ZYX [rad]; body rates ω in
body FRD [rad/s]; external force f_e in world NED [N]; external torque τ_e in body FRD [N m];
z = (z_ρ [N], z_τ [rad/s²]); thrust ρ [N] along −z_b; body torque τ̄ [N m] in body FRD.

The yaw error ψ − ψ* is wrapped to (−π, π] in the potential, its gradient and H_d (docs/conventions.md item 6).
Within ``pitch_guard`` [rad] of θ = ±π/2 (Remark 2) the Euler-rate map is evaluated at the edge of the
guard band, so the output stays finite and bounded, and ``in_guard`` reports it so callers fail safe.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams, check_compatible
from offboard.physics.rotations import Vec3
from offboard.physics.smallmat import inverse, mat_mul, rows

__all__ = ["ControlOutput", "ControllerInputError", "IdaPbcController"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_ZERO3 = (0.0, 0.0, 0.0)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
_ATT_LIMIT = 1.2  # rad, as DesiredPhysics


class ControllerInputError(ValueError):
    """The state, wrench or z given to the controller is not finite; nothing may be sent."""


class ControlOutput(NamedTuple):
    """One evaluation of the law (40) + (8), and the energy terms for monitoring.

    Attributes
    ----------
    thrust : float
        ρ [N], thrust along −z_b (positive lifts a level vehicle).
    torque : Vec3
        τ̄ [N m], body torque in body FRD to apply to the rigid body (6).
    tau : Vec3
        τ [rad/s²], the generalised rotational input of (10), i.e. u = (ρ, τ).
    euler_rates : Vec3
        η̇ = T(η) ω [rad/s].
    hamiltonian : float
        H_d [J] of (19) with V_d of (28) and (42), yaw error wrapped.
    kinetic : float
        ½ m_d |ẋ|² + ½ η̇ᵀ N η̇ [J].
    potential : float
        −m_d g x_z + ½ eᵀ K_P e [J].
    power_z : float
        Power [W] entering through the z port, ``zᵀ Gᵀ M⁻¹ M_d q̇`` (Prop. 2).
    power_ext : float
        Power [W] entering through the compensated external wrench port, ``w̃_eᵀ q̇`` (39).
    dissipation : float
        Power [W] dissipated by R_d of (35): ``k̄_T (G₁·ẋ)² + η̇ᵀ K̄_R η̇`` (≥ 0).
    in_guard : bool
        True when |θ| is within the guard band of ±π/2: the output is bounded but not the law; fail safe.
    """

    thrust: float
    torque: Vec3
    tau: Vec3
    euler_rates: Vec3
    hamiltonian: float
    kinetic: float
    potential: float
    power_z: float
    power_ext: float
    dissipation: float
    in_guard: bool


class IdaPbcController:
    """IDA-PBC controller of the paper (eqs. 8–40) for one real vehicle and one desired body.

    Parameters
    ----------
    vehicle : VehicleParams
        The real quadrotor (m, J, k_d, g).
    desired : DesiredPhysics
        The desired body (m_d, N, K_P, η*, k̄_T, K̄_R). Must satisfy :func:`check_compatible`.
    pitch_guard : float
        Half-width [rad] of the guard band around θ = ±π/2 (Remark 2); default 0.2 rad (|θ| > 78.5°).

    Raises
    ------
    ParameterError
        If the desired body is incompatible with the vehicle (K̄_R − k_d N not positive definite) or
        ``pitch_guard`` is not in (0, 0.5] rad.
    """

    def __init__(self, vehicle: VehicleParams, desired: DesiredPhysics, pitch_guard: float = 0.2) -> None:
        if not (isinstance(pitch_guard, int | float) and 0.0 < pitch_guard <= 0.5):
            raise ParameterError(f"pitch_guard must be in (0, 0.5] rad, got {pitch_guard!r}")
        self.vehicle = vehicle
        self._theta_max = 0.5 * _PI - float(pitch_guard)
        self._J = rows(vehicle.inertia)
        self._J_diag = all(x == 0.0 for i, r in enumerate(self._J) for j, x in enumerate(r) if i != j)
        self.set_desired(desired)

    # ------------------------------------------------------------------ configuration
    def set_desired(self, desired: DesiredPhysics) -> None:
        """Switch to a new desired body between two steps (no internal state: the next step uses it).

        Raises
        ------
        ParameterError
            If the new body is incompatible with the vehicle; the old one stays in force.
        """
        check_compatible(self.vehicle, desired)
        v = self.vehicle
        N = rows(desired.inertia)
        try:  # plain floats in a fixed order (smallmat): the gains do not depend on the CPU's BLAS kernel
            Ninv = inverse(N)
        except ValueError as e:
            raise ParameterError(f"desired inertia N cannot be inverted in double precision ({e}): make it "
                                 "better conditioned") from None
        KP = rows(desired.stiffness)
        KRb = rows(desired.damping_rot)
        NiKR = mat_mul(Ninv, KRb)
        kd = v.k_d
        # Precomputed products, all 3x3 tuples (see the module docstring for the reduction).
        consts = (
            desired,
            desired.attitude,
            v.mass / desired.mass,  # m/m_d
            desired.damping_thrust * v.mass / desired.mass,  # k_T_bar m/m_d
            mat_mul(Ninv, KP),
            tuple(tuple(x - kd if i == j else x for j, x in enumerate(r)) for i, r in enumerate(NiKR)),
            tuple(tuple(x - 1.0 if i == j else x for j, x in enumerate(r)) for i, r in enumerate(Ninv)),
            N,
            KP,
            KRb,
        )
        # One assignment swaps the whole law, so a step never mixes old gains with a new body.
        self._c = consts

    def set_attitude(self, attitude: Sequence[float]) -> None:
        """Move only the desired attitude η* [rad] (ZYX) between two steps, in about a microsecond.

        Outer loops choose η* every cycle; this keeps the precomputed gains and validates η* by the rules of
        :class:`DesiredPhysics` (finite, |φ*| and |θ*| < 1.2 rad).

        Raises
        ------
        ParameterError
            If η* is not three finite numbers within those bounds; the old η* stays in force.
        """
        try:
            a0, a1, a2 = (float(v) for v in attitude)
        except (TypeError, ValueError):
            raise ParameterError(f"desired attitude eta* must be 3 numbers, got {attitude!r}") from None
        if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2)):
            raise ParameterError(f"desired attitude eta* must be finite, got {tuple(attitude)}")
        if abs(a0) >= _ATT_LIMIT or abs(a1) >= _ATT_LIMIT:
            raise ParameterError(
                f"desired attitude eta* = ({a0:.3f}, {a1:.3f}, {a2:.3f}) rad: keep |phi*| and |theta*| < "
                f"{_ATT_LIMIT} rad (Euler singularity, Remark 2)"
            )
        c = self._c
        self._c = (c[0], (a0, a1, a2), *c[2:])

    @property
    def desired(self) -> DesiredPhysics:
        """The desired body in force (with the η* of the last :meth:`set_attitude`)."""
        c = self._c
        dp = c[0]
        if dp.attitude != c[1]:
            dp = replace(dp, attitude=c[1])
            self._c = (dp, *c[1:])
        return dp

    # ------------------------------------------------------------------ the law
    def step(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        euler: Sequence[float],
        rates: Sequence[float],
        force_ext: Sequence[float] = _ZERO3,
        torque_ext: Sequence[float] = _ZERO3,
        z: Sequence[float] = _ZERO4,
    ) -> ControlOutput:
        """Evaluate the law for one state.

        Parameters
        ----------
        position : 3 floats
            x_b [m], world NED.
        velocity : 3 floats
            ẋ_b [m/s], world NED.
        euler : 3 floats
            η = (φ, θ, ψ) [rad], ZYX.
        rates : 3 floats
            ω [rad/s], body FRD.
        force_ext : 3 floats
            f_e [N], external force in world NED (zeros when unknown).
        torque_ext : 3 floats
            τ_e [N m], external torque in body FRD about the CoG (zeros when unknown).
        z : 4 floats
            High-level input (z_ρ [N], z_τ [rad/s²] × 3) of (38)/(41).

        Returns
        -------
        ControlOutput

        Raises
        ------
        ControllerInputError
            If any input is not finite (nothing computed from it may be sent).
        """
        try:
            out = self._law(position, velocity, euler, rates, force_ext, torque_ext, z)
        except (ValueError, TypeError, OverflowError, ZeroDivisionError):
            out = None
        if out is None:
            raise ControllerInputError(
                self._describe_bad_input(position, velocity, euler, rates, force_ext, torque_ext, z)
            )
        return out

    def _law(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        euler: Sequence[float],
        rates: Sequence[float],
        force_ext: Sequence[float],
        torque_ext: Sequence[float],
        z: Sequence[float],
    ) -> ControlOutput | None:
        """The law itself; ``None`` when the result is not finite (the caller raises)."""
        x0, x1, x2 = position
        v0, v1, v2 = velocity
        phi, theta, psi = euler
        p, q, r = rates
        fe0, fe1, fe2 = force_ext
        te0, te1, te2 = torque_ext
        zr, z0, z1, z2 = z
        (dp, des, rm, kT, NK, ND, NI, Nm, KP, KR) = self._c
        g = self.vehicle.gravity

        in_guard = False
        tm = self._theta_max
        if theta > tm:
            theta_t, in_guard = tm, True
        elif theta < -tm:
            theta_t, in_guard = -tm, True
        else:
            theta_t = theta

        sf = math.sin(phi)
        cf = math.cos(phi)
        st = math.sin(theta)
        ct = math.cos(theta)
        sp = math.sin(psi)
        cp = math.cos(psi)
        if in_guard:
            stt = math.sin(theta_t)
            ctt = math.cos(theta_t)
        else:
            stt, ctt = st, ct
        ict = 1.0 / ctt
        tt = stt * ict

        # η̇ = T(η) ω
        ed0 = p + (sf * q + cf * r) * tt
        ed1 = cf * q - sf * r
        ed2 = (sf * q + cf * r) * ict

        # Thrust: R e3 = body z axis in world; G1 = −R e3.
        b0 = cf * st * cp + sf * sp
        b1 = cf * st * sp - sf * cp
        b2 = cf * ct
        bv = b0 * v0 + b1 * v1 + b2 * v2  # (R e3)·ẋ = −G1·ẋ
        bf = b0 * fe0 + b1 * fe1 + b2 * fe2  # −G1·f_e
        rho = kT * bv - (rm - 1.0) * bf + zr

        # Attitude error, yaw wrapped to (−π, π].
        e0 = phi - des[0]
        e1 = theta - des[1]
        e2 = psi - des[2]
        if not -_PI < e2 <= _PI:
            e2 = math.fmod(e2 + _PI, _TWO_PI)
            if e2 <= 0.0:
                e2 += _TWO_PI
            e2 -= _PI

        # Generalised torque τ (u_es + u_di + v1 rotational part).
        r0, r1, r2 = NK[0]
        s0, s1, s2 = ND[0]
        i0, i1, i2 = NI[0]
        t0 = -(r0 * e0 + r1 * e1 + r2 * e2) - (s0 * ed0 + s1 * ed1 + s2 * ed2) + (i0 * te0 + i1 * te1 + i2 * te2) + z0
        r0, r1, r2 = NK[1]
        s0, s1, s2 = ND[1]
        i0, i1, i2 = NI[1]
        t1 = -(r0 * e0 + r1 * e1 + r2 * e2) - (s0 * ed0 + s1 * ed1 + s2 * ed2) + (i0 * te0 + i1 * te1 + i2 * te2) + z1
        r0, r1, r2 = NK[2]
        s0, s1, s2 = ND[2]
        i0, i1, i2 = NI[2]
        t2 = -(r0 * e0 + r1 * e1 + r2 * e2) - (s0 * ed0 + s1 * ed1 + s2 * ed2) + (i0 * te0 + i1 * te1 + i2 * te2) + z2

        # Euler acceleration prescribed by (10): a = −k_d η̇ + τ + τ_e, minus Ṫ ω.
        kd = self.vehicle.k_d
        sec2 = ict * ict
        # Ṫ ω (rows of Ṫ times ω; first column of Ṫ is zero).
        tw0 = (cf * ed0 * tt + sf * ed1 * sec2) * q + (-sf * ed0 * tt + cf * ed1 * sec2) * r
        tw1 = -sf * ed0 * q - cf * ed0 * r
        tw2 = (cf * ed0 * ict + sf * stt * ed1 * sec2) * q + (-sf * ed0 * ict + cf * stt * ed1 * sec2) * r
        a0 = t0 + te0 - kd * ed0 - tw0
        a1 = t1 + te1 - kd * ed1 - tw1
        a2 = t2 + te2 - kd * ed2 - tw2
        # ω̇ = T⁻¹ (a − Ṫ ω)
        w0 = a0 - stt * a2
        w1 = cf * a1 + sf * ctt * a2
        w2 = -sf * a1 + cf * ctt * a2
        # τ̄ = J ω̇ + ω × Jω − τ_e
        J = self._J
        if self._J_diag:
            j0, j1, j2 = J[0][0], J[1][1], J[2][2]
            Jw0, Jw1, Jw2 = j0 * w0, j1 * w1, j2 * w2
            h0, h1, h2 = j0 * p, j1 * q, j2 * r
        else:
            (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = J
            Jw0 = j00 * w0 + j01 * w1 + j02 * w2
            Jw1 = j10 * w0 + j11 * w1 + j12 * w2
            Jw2 = j20 * w0 + j21 * w1 + j22 * w2
            h0 = j00 * p + j01 * q + j02 * r
            h1 = j10 * p + j11 * q + j12 * r
            h2 = j20 * p + j21 * q + j22 * r
        tq0 = Jw0 + q * h2 - r * h1 - te0
        tq1 = Jw1 + r * h0 - p * h2 - te1
        tq2 = Jw2 + p * h1 - q * h0 - te2

        # Energies and port powers (Prop. 2, eq. 35 with 36).
        (n00, n01, n02), (n10, n11, n12), (n20, n21, n22) = Nm
        Ned0 = n00 * ed0 + n01 * ed1 + n02 * ed2
        Ned1 = n10 * ed0 + n11 * ed1 + n12 * ed2
        Ned2 = n20 * ed0 + n21 * ed1 + n22 * ed2
        (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = KP
        md = dp.mass
        kinetic = 0.5 * (md * (v0 * v0 + v1 * v1 + v2 * v2) + ed0 * Ned0 + ed1 * Ned1 + ed2 * Ned2)
        potential = -md * g * x2 + 0.5 * (
            e0 * (k00 * e0 + k01 * e1 + k02 * e2)
            + e1 * (k10 * e0 + k11 * e1 + k12 * e2)
            + e2 * (k20 * e0 + k21 * e1 + k22 * e2)
        )
        power_z = -zr * bv / rm + z0 * Ned0 + z1 * Ned1 + z2 * Ned2
        fv = fe0 * v0 + fe1 * v1 + fe2 * v2
        power_ext = bf * bv + (fv - bf * bv) / rm + te0 * ed0 + te1 * ed1 + te2 * ed2
        (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = KR
        dissipation = dp.damping_thrust * bv * bv + (
            ed0 * (c00 * ed0 + c01 * ed1 + c02 * ed2)
            + ed1 * (c10 * ed0 + c11 * ed1 + c12 * ed2)
            + ed2 * (c20 * ed0 + c21 * ed1 + c22 * ed2)
        )
        hamiltonian = kinetic + potential

        if not (
            math.isfinite(rho)
            and math.isfinite(tq0 + tq1 + tq2)
            and math.isfinite(hamiltonian + power_ext + power_z + x0 + x1)
        ):
            return None
        return ControlOutput(
            rho, (tq0, tq1, tq2), (t0, t1, t2), (ed0, ed1, ed2), hamiltonian, kinetic, potential,
            power_z, power_ext, dissipation, in_guard,
        )

    @staticmethod
    def _describe_bad_input(*groups: Sequence[float]) -> str:
        names = ("position", "velocity", "euler", "rates", "force_ext", "torque_ext", "z")
        sizes = (3, 3, 3, 3, 3, 3, 4)
        for name, size, g in zip(names, sizes, groups, strict=True):
            try:
                values = [float(x) for x in g]
            except (TypeError, ValueError):
                return f"controller input {name} must be {size} numbers, got {g!r}; refusing to compute a setpoint"
            if len(values) != size:
                return f"controller input {name} must be {size} numbers, got {len(values)}; refusing to compute"
        bad = [n for n, g in zip(names, groups, strict=True) if not all(math.isfinite(float(x)) for x in g)]
        if bad:
            return f"non-finite controller input in {', '.join(bad)}; refusing to compute a setpoint"
        return "controller output overflowed (state far outside the flight envelope); refusing to send it"
