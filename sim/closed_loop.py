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
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from offboard.physics.idapbc import ControlOutput, IdaPbcController
from offboard.physics.rotations import Quat, Vec3, euler_from_quat
from sim.rigid_body import RigidBody, WrenchFunction

__all__ = ["ClosedLoopResult", "ZInput", "simulate"]

ZInput = Sequence[float] | Callable[[float], Sequence[float]]
"""High-level input z = (z_ρ [N], z_τ [rad/s²] × 3): constant, or a function of time [s]."""

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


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
        τ̄ [N m], body FRD, commanded.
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
) -> ClosedLoopResult:
    """Run the closed loop for ``duration`` [s] from the body's current state (the body is advanced in place).

    Parameters
    ----------
    body : RigidBody
        The plant (its drag is unknown to the controller).
    controller : IdaPbcController
        The law; it must model the same mass and inertia as the plant for the paper's results to hold.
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

    Returns
    -------
    ClosedLoopResult
    """
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 [s], got {duration!r}")
    if not (math.isfinite(control_dt) and control_dt > 0.0):
        raise ValueError(f"control_dt must be finite and > 0 [s], got {control_dt!r}")
    if int(physics_substeps) != physics_substeps or physics_substeps < 1:
        raise ValueError(f"physics_substeps must be an integer >= 1, got {physics_substeps!r}")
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
        asin, atan2 = math.asin, math.atan2
        for k in range(n):
            t = body.time
            s = body.flat
            pos, vel, rates = (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[10], s[11], s[12])
            w, x, y, zq = s[6], s[7], s[8], s[9]  # unit quaternion (renormalised every step)
            if sensor is not None:
                fe, te = flat(t, s) if flat is not None else sensor(t, pos, vel, (w, x, y, zq), rates)
            if z_fn is not None:
                zk = z_fn(t)
            sp = 2.0 * (w * y - zq * x)
            euler = (
                atan2(2.0 * (w * x + y * zq), 1.0 - 2.0 * (x * x + y * y)),
                asin(1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)),
                atan2(2.0 * (w * zq + x * y), 1.0 - 2.0 * (y * y + zq * zq)),
            )
            out = ctrl_step(pos, vel, euler, rates, fe, te, zk)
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
    return _result(times, states, outs, fes, tes)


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
    w, x, y, zq = quat.T
    # ZYX Euler angles, vectorised (same formulas as offboard.physics.rotations.euler_from_quat).
    sinp = np.clip(2.0 * (w * y - zq * x), -1.0, 1.0)
    euler = np.column_stack((
        np.arctan2(2.0 * (w * x + y * zq), 1.0 - 2.0 * (x * x + y * y)),
        np.arcsin(sinp),
        np.arctan2(2.0 * (w * zq + x * y), 1.0 - 2.0 * (y * y + zq * zq)),
    ))
    n = len(outs)

    def col(i: int) -> np.ndarray:
        return np.fromiter((o[i] for o in outs), float, n)

    return ClosedLoopResult(
        t=np.array(times),
        position=S[:, 0:3],
        velocity=S[:, 3:6],
        quaternion=quat,
        euler=euler,
        rates=S[:, 10:13],
        thrust=col(0),
        torque=_stack([o[1] for o in outs], 3),
        force_ext=_stack(fes, 3),
        torque_ext=_stack(tes, 3),
        hamiltonian=col(4),
        dissipation=col(9),
        power_z=col(7),
        power_ext=col(8),
        in_guard=np.fromiter((o[10] for o in outs), bool, n),
    )
