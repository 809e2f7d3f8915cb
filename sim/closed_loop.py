"""Closed loop of the plant (:mod:`sim.rigid_body`) and the IDA-PBC controller (:mod:`offboard.physics.idapbc`).

Two ways to close the loop:

* **sampled** (default): every ``control_dt`` [s] the sampled state goes through the app's own control cycle,
  :meth:`offboard.flight.cycle.ControlCycle.step`, with the ideal output adapter
  (:class:`~offboard.output.adapters.IdealOutput`), the fixed-input task
  (:class:`~offboard.tasks.fixed.FixedInputTask`: the scenario's z and the desired body's η*) and a wrench source
  that gives the known wrench (:class:`KnownWrench`); the setpoint (ρ, τ̄) it returns is held constant
  (zero-order hold) over ``physics_substeps`` RK4 steps of the plant. So what the plant gets is what the app
  would command, pre-checks, Euler guard band and NaN/Inf guard included;
* **continuous**: the law is evaluated inside the integrator, at every RK4 stage (the ideal continuous law, used
  to check the closed loop against the target dynamics (41)). The cycle is not used there: it answers one
  sample at a time, and a stage of RK4 is not a sample (its pre-checks, records and task would be run four
  times per step at intermediate states the app never sees); the law is called directly, with the same
  task's z.

The actuator is ideal (the commanded thrust and body torque act on the body), as in the paper's simulations;
the rotor model of :mod:`sim.rotors` belongs to the emulator. The plant's drag (in
:class:`~sim.rigid_body.RigidBodyParams`) is never known to the controller. The external wrench the controller
is told (``known_wrench``) is by default the plant's own external wrench at the sample (a perfect
force/torque sensor, as in the paper), or nothing, or any other callable (an estimate).

The controller must model the plant it drives (same mass, inertia and gravity): :func:`simulate` refuses a
mismatch unless ``allow_model_mismatch=True`` (robustness tests). A run whose state or controller output
stops being finite raises :class:`ClosedLoopDivergedError` with the time at which it happened; a sample at which
the cycle fails safe for another reason (the pitch in the Euler guard band of Remark 2, a tilt beyond
1.5 × ``max_tilt``) raises :class:`ClosedLoopFailsafeError` (a subclass): the app would stop commanding there.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.flight.cycle import ControlCycle, Failsafe
from offboard.output.adapters import IdealOutput, Setpoint
from offboard.physics.idapbc import ControllerInputError, ControlOutput, IdaPbcController
from offboard.physics.rotations import Quat, Vec3, euler_from_quat
from offboard.tasks.base import TaskOutput
from offboard.tasks.fixed import FixedInputTask, ZInput
from offboard.telemetry.state import HEARTBEAT, POSITION, Attitude, LocalPosition, TelemetryState
from offboard.telemetry.wrench import WrenchReading
from sim.quat_series import euler_from_quats
from sim.rigid_body import RigidBody, Wrench, WrenchFunction

__all__ = ["ClosedLoopDivergedError", "ClosedLoopFailsafeError", "ClosedLoopResult", "KnownWrench", "ZInput",
           "simulate"]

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


class ClosedLoopFailsafeError(ClosedLoopDivergedError):
    """The app's control cycle failed safe at a sample for a reason other than a non-finite output (the pitch in
    the Euler guard band of Remark 2, a tilt beyond 1.5 × ``max_tilt``): the app would stop commanding there.

    A subclass of :class:`ClosedLoopDivergedError`, so callers that stop on a run that cannot go on catch both.

    Attributes
    ----------
    t : float
        Simulated time [s] of the sample.
    reason : str
        The cycle's failsafe reason.
    """

    def __init__(self, t: float, reason: str, message: str | None = None) -> None:
        self.reason = reason
        super().__init__(t, RuntimeError(reason),
                         message or f"the control cycle failed safe at t = {float(t):.4g} s: {reason} "
                                    "(the app would stop commanding here)")


class KnownWrench:
    """Wrench source of the simulator's control cycle: the (f_e, τ_e) the controller is told at each sample.

    ``wrench(t, position, velocity, quaternion, rates) -> (f_e [N] world NED, τ_e [N m] body FRD)`` evaluated at
    the sampled plant state (the plant's own external wrench: a perfect force/torque sensor, as in the paper; or
    an estimate), or None: zeros. :meth:`sample` evaluates it before each cycle step; :meth:`read` gives it to the
    cycle (one :class:`WrenchReading`, updated in place by :meth:`sample`). The contact normal force reported is
    f_e's world z (None when nothing is known).
    """

    name = "known"
    uses_commands = False
    measures_torque = False  # (the conversion's torque trim stays off in the simulator's closed loop)

    def __init__(self, wrench: WrenchFunction | None) -> None:
        self.wrench = wrench
        self._flat = getattr(wrench, "wrench_flat", None)
        self.notes: list[str] = []
        self._reading = WrenchReading(_ZERO3, _ZERO3)

    def sample(self, t: float, s: Sequence[float]) -> Wrench:
        """Evaluate the wrench at time ``t`` [s] and the 13 flat states ``s``; returns (f_e, τ_e)."""
        w = self.wrench
        if w is None:
            return _ZERO3, _ZERO3
        flat = self._flat
        fe, te = flat(t, s) if flat is not None else w(t, (s[0], s[1], s[2]), (s[3], s[4], s[5]),
                                                       (s[6], s[7], s[8], s[9]), (s[10], s[11], s[12]))
        r = self._reading  # one reading, updated in place: the cycle keeps none of it beyond its step
        r.force, r.torque, r.contact_force = fe, te, fe[2]
        return fe, te

    def read(self, att: Attitude, state: TelemetryState, tool_offset: Vec3) -> WrenchReading:
        return self._reading

    def after_task(self, now: float, out: TaskOutput) -> None:
        return None

    def commanded(self, applied: tuple[float, Vec3] | None) -> None:
        return None


class _FixedAttitude:
    """The law as the cycle calls it, :meth:`set_attitude` with the η* already in force skipped (the same tuple as
    the last one passed, the fixed task's): the law's state would be the same, and nothing else changes the law
    during a run. ``step`` is the law's own (bound method: no wrapper to go through).
    """

    def __init__(self, law: IdaPbcController) -> None:
        self.law = law
        self.vehicle = law.vehicle
        self._set_attitude = law.set_attitude
        self.step = law.step
        self._eta: Sequence[float] | None = None

    def set_attitude(self, attitude: Sequence[float]) -> None:
        if attitude is not self._eta:
            self._set_attitude(attitude)
            self._eta = attitude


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
        The controller's pitch-guard flag (continuous mode; sampled, the cycle fails safe in the guard band,
        so it is all False).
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
    max_tilt: float = math.pi,
) -> ClosedLoopResult:
    """Run the closed loop for ``duration`` [s] from the body's current state (the body is advanced in place).

    Parameters
    ----------
    body : RigidBody
        The plant (its drag is unknown to the controller).
    controller : IdaPbcController
        The law; it must model the same mass [kg], inertia [kg m²] and gravity [m/s²] as the plant (the
        paper's results hold only then), unless ``allow_model_mismatch``. Its η* (``controller.desired``) is
        the task's.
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
    max_tilt : float
        The cycle's tilt limit [rad] (sampled mode): beyond 1.5 × it the cycle fails safe. The default π never
        cuts a run (a tilt is at most π).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError
        For a non-finite or non-positive ``duration`` or ``control_dt``, a ``duration`` shorter than one control
        period, bad ``physics_substeps`` or ``z``, or a plant the controller does not model.
    ClosedLoopDivergedError
        If the state or the controller output stops being finite during the run (``.t`` says when);
        :class:`ClosedLoopFailsafeError` if the cycle fails safe for another reason.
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
    task = FixedInputTask(z, controller.desired.attitude)
    if known_wrench is True:
        sensor = wrench
    elif known_wrench is False:
        sensor = None
    else:
        sensor = known_wrench
    try:
        if continuous:
            return _continuous(body, controller, n, control_dt, wrench, sensor, task)
        return _sampled(body, controller, n, control_dt, int(physics_substeps), wrench, sensor, task, max_tilt)
    except ClosedLoopDivergedError:
        raise
    except (ControllerInputError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        raise ClosedLoopDivergedError(body.time, exc) from exc


def _sampled(
    body: RigidBody, controller: IdaPbcController, n: int, control_dt: float, nsub: int,
    wrench: WrenchFunction | None, sensor: WrenchFunction | None, task: FixedInputTask, max_tilt: float,
) -> ClosedLoopResult:
    """Sampled mode: each sample through the app's control cycle, its setpoint held over the period."""
    source = KnownWrench(sensor)
    law = _FixedAttitude(controller)
    cycle = ControlCycle(law, IdealOutput(), source, max_tilt=max_tilt,  # type: ignore[arg-type]
                         position_name="simulated position")
    cycle.task = task
    cycle.start_task()
    # The position is stamped at every sample, so it is never stale (limit 50 ms); the heartbeat, stamped once,
    # has no limit (the simulated autopilot is always there).
    state = TelemetryState({POSITION: control_dt, HEARTBEAT: math.inf})
    state.stamp(HEARTBEAT, body.time)
    stamp = state.stamp
    cycle_step = cycle.step
    sample = source.sample
    t_start = body.time
    h = control_dt / nsub
    step = body.step
    # Fast path: the sensor is the plant's wrench, so its value at the sample is also RK4's first stage.
    reuse = sensor is wrench and sensor is not None and nsub == 1
    # The figures of each sample are kept, not the records: 10^4 retained records would make the cyclic garbage
    # collector sweep them again and again (about 4 µs a sample). The law's output holds the record's thrust,
    # torque and energies (the cycle copies them from it) and τ; the known wrench is the record's (f_e, τ_e).
    states: list[tuple[float, ...]] = []
    times: list[float] = []
    outs: list[ControlOutput] = []
    wrenches: list[Wrench] = []
    for k in range(n + 1):
        t = body.time
        s = body.flat
        fe_te = sample(t, s)
        state.position = LocalPosition(t, (s[0], s[1], s[2]), (s[3], s[4], s[5]))
        stamp(POSITION, t)
        sp = cycle_step(Attitude(t, euler_from_quat((s[6], s[7], s[8], s[9])), (s[10], s[11], s[12])), state, False)
        if not isinstance(sp, Setpoint) or sp.neutral:
            raise _stopped(t, sp, cycle.last_output)
        times.append(t)
        states.append(s)
        outs.append(cycle.last_output)  # type: ignore[arg-type]
        wrenches.append(fe_te)
        if k == n:
            break  # the final state: its sample is recorded, not applied
        v = sp.values  # (ρ [N], τ̄ [N m]) of the ideal adapter: what the app would command
        rho, tq = v[0], (v[1], v[2], v[3])
        if reuse:
            step(h, rho, tq, wrench, fe_te)
        else:
            for _ in range(nsub):
                step(h, rho, tq, wrench)
        body.time = t_start + (k + 1) * control_dt  # no drift from summing the steps
    m = len(outs)

    def col(i: int) -> np.ndarray:
        return np.fromiter((o[i] for o in outs), float, m)

    return _result(times, states, col(0), [o[1] for o in outs], [o[2] for o in outs], [w[0] for w in wrenches],
                   [w[1] for w in wrenches], col(4), col(9), col(7), col(8), np.zeros(m, bool))


def _stopped(t: float, result: Setpoint | Failsafe, u: ControlOutput | None) -> ClosedLoopDivergedError:
    """The error for a sample at time ``t`` [s] the cycle answered with ``result`` instead of a record; ``u`` is the
    law's output at that sample (None: the cycle stopped before the law)."""
    if isinstance(result, Failsafe):
        if u is None or u.in_guard:  # a pre-check (tilt) or the guard band: the app would stop here
            return ClosedLoopFailsafeError(t, result.reason)
        return ClosedLoopDivergedError(t, FloatingPointError(result.reason))  # the NaN/Inf guard
    return ClosedLoopDivergedError(t, RuntimeError(f"the cycle answered {result!r} with the task running"))


def _continuous(
    body: RigidBody, controller: IdaPbcController, n: int, control_dt: float,
    wrench: WrenchFunction | None, sensor: WrenchFunction | None, task: FixedInputTask,
) -> ClosedLoopResult:
    """Continuous mode: the law itself at every RK4 stage (see the module docstring)."""
    ctrl_step = controller.step
    z_at = task.z_at

    def evaluate(t: float, s: Sequence[float]) -> tuple[ControlOutput, Vec3, Vec3]:
        pos, vel, quat, rates = (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]), (
            s[10], s[11], s[12])
        fe, te = (_ZERO3, _ZERO3) if sensor is None else sensor(t, pos, vel, quat, rates)
        out = ctrl_step(pos, vel, euler_from_quat(quat), rates, fe, te, z_at(t))
        return out, fe, te

    def control(t: float, pos: Vec3, vel: Vec3, quat: Quat, rates: Vec3, fe: Vec3, te: Vec3) -> tuple[float, Vec3]:
        if sensor is not wrench:
            fe, te = (_ZERO3, _ZERO3) if sensor is None else sensor(t, pos, vel, quat, rates)
        out = ctrl_step(pos, vel, euler_from_quat(quat), rates, fe, te, z_at(t))
        return out.thrust, out.torque

    t_start = body.time
    states: list[tuple[float, ...]] = []
    times: list[float] = []
    outs: list[ControlOutput] = []
    fes: list[Vec3] = []
    tes: list[Vec3] = []
    for k in range(n + 1):
        t = body.time
        s = body.flat
        out, fe, te = evaluate(t, s)
        times.append(t)
        states.append(s)
        outs.append(out)
        fes.append(fe)
        tes.append(te)
        if k == n:
            break  # the final state: evaluated, not applied
        body.step_controlled(control_dt, control, wrench)
        body.time = t_start + (k + 1) * control_dt  # no drift from summing the steps
    m = len(outs)

    def col(i: int) -> np.ndarray:
        return np.fromiter((o[i] for o in outs), float, m)

    return _result(times, states, col(0), [o[1] for o in outs], [o[2] for o in outs], fes, tes, col(4), col(9),
                   col(7), col(8), np.fromiter((o[10] for o in outs), bool, m))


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
    thrust: np.ndarray,
    torque: list[Vec3],
    tau: list[Vec3],
    fes: list[Vec3],
    tes: list[Vec3],
    hamiltonian: np.ndarray,
    dissipation: np.ndarray,
    power_z: np.ndarray,
    power_ext: np.ndarray,
    in_guard: np.ndarray,
) -> ClosedLoopResult:
    S = _stack(states, 13)
    quat = S[:, 6:10]
    return ClosedLoopResult(
        t=np.array(times),
        position=S[:, 0:3],
        velocity=S[:, 3:6],
        quaternion=quat,
        euler=euler_from_quats(quat),
        rates=S[:, 10:13],
        thrust=thrust,
        torque=_stack(torque, 3),
        tau=_stack(tau, 3),
        force_ext=_stack(fes, 3),
        torque_ext=_stack(tes, 3),
        hamiltonian=hamiltonian,
        dissipation=dissipation,
        power_z=power_z,
        power_ext=power_ext,
        in_guard=in_guard,
    )
