"""Closed loop of the plant (:mod:`sim.rigid_body`) and the IDA-PBC controller (:mod:`offboard.physics.idapbc`).

Two ways to close the loop:

* **sampled** (default): the controller runs every ``control_dt`` [s] on the sampled state and its output
  (ρ, τ̄) is held constant (zero-order hold) over ``physics_substeps`` RK4 steps of the plant;
* **continuous**: the controller is evaluated inside the integrator, at every RK4 stage (the ideal continuous
  law; used to check the closed loop against the target dynamics (41)).

The actuator is ideal (the commanded thrust and body torque act on the body), as in the paper's simulations;
the rotor model of :mod:`sim.rotors` belongs to the emulator. The plant's drag (in
:class:`~sim.rigid_body.RigidBodyParams`) is never known to the controller. The external wrench the controller
is told (``known_wrench``) is by default the plant's own external wrench at the sample (a perfect
force/torque sensor, as in the paper), or nothing, or any other callable (an estimate).

The controller must model the plant it drives (same mass, inertia and gravity): :func:`simulate` refuses a
mismatch unless ``allow_model_mismatch=True`` (robustness tests). A run whose state or controller output
stops being finite raises :class:`ClosedLoopDivergedError` with the time at which it happened.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from offboard.physics.idapbc import ControllerInputError, ControlOutput, IdaPbcController
from offboard.physics.rotations import Quat, Vec3, euler_from_quat
from sim.quat_series import euler_from_quats
from sim.rigid_body import RigidBody, WrenchFunction

__all__ = ["ClosedLoopDivergedError", "ClosedLoopResult", "ZInput", "simulate"]

ZInput = Sequence[float] | Callable[[float], Sequence[float]]
"""High-level input z = (z_ρ [N], z_τ [rad/s²] × 3): constant, or a function of time [s]."""

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


class ClosedLoopDivergedError(FloatingPointError):
    """The closed loop blew up: the plant state or the controller output stopped being finite.

    Attributes
    ----------
    t : float
        Simulated time [s] of the control sample at which it was detected.
    cause : BaseException
        The error raised by the controller or the plant.
    """

    def __init__(self, t: float, cause: BaseException, message: str | None = None) -> None:
        self.t = float(t)
        self.cause = cause
        super().__init__(message or f"the closed loop diverged at t = {self.t:.4g} s ({cause})")


@dataclass(frozen=True)
class ClosedLoopResult:
    """Time series of one closed-loop run, one row per control sample plus the final state.

    Attributes
    ----------
    t : (n,) array
        Time [s].
    position, velocity : (n, 3) arrays
        CoG position [m] and velocity [m/s], world NED.
    quaternion : (n, 4) array
        Attitude (w, x, y, z), body → world.
    euler : (n, 3) array
        ZYX Euler angles (φ, θ, ψ) [rad].
    rates : (n, 3) array
        Body rates ω [rad/s], body FRD.
    thrust : (n,) array
        ρ [N] commanded (along −z_b); the last row is computed at the final state but not applied.
    torque : (n, 3) array
        τ̄ [N m], body FRD, commanded (the body torque after the precompensation (8)).
    tau : (n, 3) array
        τ [rad/s²], the generalised rotational input u = (ρ, τ) of (40) before the precompensation.
    force_ext, torque_ext : (n, 3) arrays
        External wrench the controller was told at each sample: f_e [N] world NED, τ_e [N m] body FRD.
    hamiltonian, dissipation, power_z, power_ext : (n,) arrays
        H_d [J] and the port powers [W] reported by the controller (:class:`ControlOutput`).
    in_guard : (n,) bool array
        The controller's pitch-guard flag.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    tau: np.ndarray
    force_ext: np.ndarray
    torque_ext: np.ndarray
    hamiltonian: np.ndarray
    dissipation: np.ndarray
    power_z: np.ndarray
    power_ext: np.ndarray
    in_guard: np.ndarray


def _as_z(z: ZInput) -> tuple[Callable[[float], Sequence[float]] | None, tuple[float, ...]]:
    if callable(z):
        return z, (0.0, 0.0, 0.0, 0.0)
    zc = tuple(float(v) for v in z)
    if len(zc) != 4 or not all(math.isfinite(v) for v in zc):
        raise ValueError(f"z must be 4 finite numbers (z_rho [N], z_tau [rad/s^2] x 3), got {z!r}")
    return None, zc


def simulate(
    body: RigidBody,
    controller: IdaPbcController,
    duration: float,
    *,
    control_dt: float = 1e-3,
    physics_substeps: int = 1,
    wrench: WrenchFunction | None = None,
    known_wrench: bool | WrenchFunction = True,
    z: ZInput = (0.0, 0.0, 0.0, 0.0),
    continuous: bool = False,
    allow_model_mismatch: bool = False,
) -> ClosedLoopResult:
    """Run the closed loop for ``duration`` [s] from the body's current state (the body is advanced in place).

    Parameters
    ----------
    body : RigidBody
        The plant (its drag is unknown to the controller).
    controller : IdaPbcController
        The law; it must model the same mass [kg], inertia [kg m²] and gravity [m/s²] as the plant (the
        paper's results hold only then), unless ``allow_model_mismatch``.
    duration : float
        Simulated time [s]; the number of control samples is ``round(duration / control_dt)``.
    control_dt : float
        Controller period [s] (sampled mode) or RK4 step [s] (continuous mode).
    physics_substeps : int
        RK4 steps of the plant per control period in sampled mode (physics step = control_dt / substeps).
    wrench : callable, optional
        External wrench on the plant, ``wrench(t, position, velocity, quaternion, rates) -> (f_world, τ_body)``,
        evaluated at every RK4 stage (contact, scripted disturbances).
    known_wrench : bool or callable
        What the controller is told as (f_e, τ_e): ``True`` — ``wrench`` at the sampled state (a perfect sensor;
        in continuous mode at every stage); ``False`` — zeros; a callable — its value (an estimate).
    z : 4 floats or callable
        High-level input z = (z_ρ [N], z_τ [rad/s²] × 3), or a function of time returning it.
    continuous : bool
        Evaluate the controller at every RK4 stage instead of holding it over the control period.
    allow_model_mismatch : bool
        Accept a plant whose mass, inertia or gravity differ from the controller's vehicle (robustness tests).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError
        For a non-finite or non-positive ``duration`` or ``control_dt``, a ``duration`` shorter than one control
        period, bad ``physics_substeps`` or ``z``, or a plant the controller does not model.
    ClosedLoopDivergedError
        If the state or the controller output stops being finite during the run (``.t`` says when).
    """
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 [s], got {duration!r}")
    if not (math.isfinite(control_dt) and control_dt > 0.0):
        raise ValueError(f"control_dt must be finite and > 0 [s], got {control_dt!r}")
    if duration < control_dt:
        raise ValueError(
            f"duration {duration!r} s is shorter than one control period control_dt = {control_dt!r} s: "
            "nothing would be simulated"
        )
    if int(physics_substeps) != physics_substeps or physics_substeps < 1:
        raise ValueError(f"physics_substeps must be an integer >= 1, got {physics_substeps!r}")
    if not allow_model_mismatch:
        _check_same_model(body, controller)
    n = max(1, round(duration / control_dt))
    z_fn, z_const = _as_z(z)
    if known_wrench is True:
        sensor = wrench
    elif known_wrench is False:
        sensor = None
    else:
        sensor = known_wrench

    t_start = body.time
    states: list[tuple[float, ...]] = []
    times: list[float] = []
    outs: list[ControlOutput] = []
    fes: list[Vec3] = []
    tes: list[Vec3] = []
    ctrl_step = controller.step

    def evaluate(t: float, s: Sequence[float]) -> tuple[ControlOutput, Vec3, Vec3]:
        pos, vel, quat, rates = (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]), (
            s[10], s[11], s[12])
        fe, te = (_ZERO3, _ZERO3) if sensor is None else sensor(t, pos, vel, quat, rates)
        zk = z_const if z_fn is None else z_fn(t)
        out = ctrl_step(pos, vel, euler_from_quat(quat), rates, fe, te, zk)
        return out, fe, te

    try:
        if continuous:
            def control(
                t: float, pos: Vec3, vel: Vec3, quat: Quat, rates: Vec3, fe: Vec3, te: Vec3
            ) -> tuple[float, Vec3]:
                if sensor is not wrench:
                    fe, te = (_ZERO3, _ZERO3) if sensor is None else sensor(t, pos, vel, quat, rates)
                zk = z_const if z_fn is None else z_fn(t)
                out = ctrl_step(pos, vel, euler_from_quat(quat), rates, fe, te, zk)
                return out.thrust, out.torque

            for k in range(n):
                t = body.time
                s = body.flat
                out, fe, te = evaluate(t, s)
                times.append(t)
                states.append(s)
                outs.append(out)
                fes.append(fe)
                tes.append(te)
                body.step_controlled(control_dt, control, wrench)
                body.time = t_start + (k + 1) * control_dt  # no drift from summing the steps
        else:
            h = control_dt / physics_substeps
            nsub = int(physics_substeps)
            step = body.step
            # Fast path: the sensor is the plant's wrench, so its value at the sample is also RK4's first stage.
            reuse = sensor is wrench and sensor is not None and nsub == 1
            flat = getattr(sensor, "wrench_flat", None)
            fe = te = _ZERO3
            zk = z_const
            for k in range(n):
                t = body.time
                s = body.flat
                pos, vel, rates = (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[10], s[11], s[12])
                quat = (s[6], s[7], s[8], s[9])
                if sensor is not None:
                    fe, te = flat(t, s) if flat is not None else sensor(t, pos, vel, quat, rates)
                if z_fn is not None:
                    zk = z_fn(t)
                out = ctrl_step(pos, vel, euler_from_quat(quat), rates, fe, te, zk)
                times.append(t)
                states.append(s)
                outs.append(out)
                fes.append(fe)
                tes.append(te)
                rho, tq = out.thrust, out.torque
                if reuse:
                    step(h, rho, tq, wrench, (fe, te))
                else:
                    for _ in range(nsub):
                        step(h, rho, tq, wrench)
                body.time = t_start + (k + 1) * control_dt  # no drift from summing the steps
        out, fe, te = evaluate(body.time, body.flat)
        times.append(body.time)
        states.append(body.flat)
        outs.append(out)
        fes.append(fe)
        tes.append(te)
    except (ControllerInputError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        raise ClosedLoopDivergedError(body.time, exc) from exc
    return _result(times, states, outs, fes, tes)


def _check_same_model(body: RigidBody, controller: IdaPbcController) -> None:
    """Raise ValueError unless the plant has the controller's mass, inertia and gravity (to rounding)."""
    p, v = body.params, controller.vehicle
    diffs = []
    if not math.isclose(p.mass, v.mass, rel_tol=1e-9):
        diffs.append(f"mass {p.mass:g} kg vs {v.mass:g} kg")
    if not np.allclose(np.array(p.inertia), np.array(v.inertia), rtol=1e-9, atol=1e-12):
        diffs.append(f"inertia {p.inertia} vs {v.inertia} kg m^2")
    if not math.isclose(p.gravity, v.gravity, rel_tol=1e-9):
        diffs.append(f"gravity {p.gravity:g} vs {v.gravity:g} m/s^2")
    if diffs:
        raise ValueError(
            "the plant differs from the vehicle the controller models (plant vs controller: " + "; ".join(diffs)
            + "); pass allow_model_mismatch=True to run it anyway (robustness tests)"
        )


def _stack(rows: Sequence[Sequence[float]], width: int) -> np.ndarray:
    """(len(rows), width) float array from equal-length rows (faster than np.array on a list of tuples)."""
    flat = itertools.chain.from_iterable(rows)
    return np.fromiter(flat, float, width * len(rows)).reshape(len(rows), width)


def _result(
    times: list[float],
    states: list[tuple[float, ...]],
    outs: list[ControlOutput],
    fes: list[Vec3],
    tes: list[Vec3],
) -> ClosedLoopResult:
    S = _stack(states, 13)
    quat = S[:, 6:10]
    n = len(outs)

    def col(i: int) -> np.ndarray:
        return np.fromiter((o[i] for o in outs), float, n)

    return ClosedLoopResult(
        t=np.array(times),
        position=S[:, 0:3],
        velocity=S[:, 3:6],
        quaternion=quat,
        euler=euler_from_quats(quat),
        rates=S[:, 10:13],
        thrust=col(0),
        torque=_stack([o[1] for o in outs], 3),
        tau=_stack([o[2] for o in outs], 3),
        force_ext=_stack(fes, 3),
        torque_ext=_stack(tes, 3),
        hamiltonian=col(4),
        dissipation=col(9),
        power_z=col(7),
        power_ext=col(8),
        in_guard=np.fromiter((o[10] for o in outs), bool, n),
    )
