"""From a flight's record to the body the vehicle became: checks, fits, achieved against desired.

:func:`verify` checks that the record can support a fit (each refusal named: no step windows, too few steps in
a direction, a saturated window, a window shorter than the fitted body's 5 % settling time ("never settled"), an
in-flight parameter change, a record that stops before the task's end), fits every axis flown
(:mod:`offboard.verification.fit`) and compares with the desired body:
N̂ = K_P/â₀, K̂_R = K_P â₁/â₀ per rotational axis (the gauge K̂_P = K_P, see the fit module), m̂_d = k̄_T/â and the
thrust input's mass 1/b̂ along thrust (the law promises 1/b = m, the vehicle file's mass). Each comes with a 95 %
interval from the jackknife over its axis's windows (two neighbouring windows deleted at a time when there are six
or more: :func:`offboard.verification.fit.jackknife_block`). The model of every axis is the law's own loop: sampled
once per cycle and held, acting after the dead time and through the lag that
:mod:`offboard.verification.timing` measures from the record (reported per axis in :attr:`Verification.loop`,
beside the continuous fit's figures, which leave that delay in the body). The verdict is 0 when every ratio
achieved / desired is within the tolerance — the body fitted in the law's loop and the body as flown (the loop's
delay left in it) both — 3 when one is not, 2 when the record was refused — also when an
interval spans the whole tolerance band and beyond (the record cannot decide).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.output.motor_lead import MotorLeadParams
from offboard.physics.params import DesiredPhysics
from offboard.tasks.verify import settling_time
from offboard.verification.fit import (
    AxisFit,
    ThrustFit,
    ThrustPlant,
    Window,
    fit_rotation,
    fit_thrust,
    jackknife,
    jackknife_block,
    simulate_rotation,
    simulate_thrust,
)
from offboard.verification.loop import LoopTiming
from offboard.verification.record import AXES, FlightRecord, StepWindow, directions, step_windows
from offboard.verification.timing import rotation_timing, thrust_timing

__all__ = ["EXIT_FAIL", "EXIT_OK", "EXIT_REFUSED", "Quantity", "Verification", "VerifyRules", "verify"]

EXIT_OK, EXIT_REFUSED, EXIT_FAIL = 0, 2, 3
DONE_PHASE = "verify_done"


@dataclass(frozen=True)
class VerifyRules:
    """What a record must offer, and the verdict's tolerance.

    Parameters
    ----------
    tolerance : float
        Largest |achieved / desired − 1| for exit 0, in (0, 1].
    min_steps : int
        Fewest steps per direction (up and down) on every axis flown, >= 2 (the jackknife needs 3 windows).
    max_saturated : float
        Largest fraction of saturated setpoints in a window, in [0, 1].
    level : float
        Confidence level of the intervals, in (0.5, 1).
    require_done : bool
        Refuse a record without the task's final phase (``verify_done``): the flight stopped before its end.
    """

    tolerance: float = 0.10
    min_steps: int = 2
    max_saturated: float = 0.02
    level: float = 0.95
    require_done: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and 0.0 < self.tolerance <= 1.0):
            raise ValueError(f"--tolerance must be in (0, 1] (0.1 = 10 %), got {self.tolerance!r}")
        if not isinstance(self.min_steps, int) or self.min_steps < 2:
            raise ValueError(f"min_steps must be an integer >= 2, got {self.min_steps!r}")
        if not 0.0 <= self.max_saturated <= 1.0:
            raise ValueError(f"max_saturated must be in [0, 1], got {self.max_saturated!r}")
        if not 0.5 < self.level < 1.0:
            raise ValueError(f"level must be in (0.5, 1), got {self.level!r}")


@dataclass(frozen=True)
class Quantity:
    """One achieved quantity against its desired value.

    Attributes
    ----------
    name : str
        ``N_roll``, ``K_R_roll``, … ``m_d``, ``m_thrust``.
    unit : str
    desired, achieved : float
    low, high : float
        The interval of ``achieved`` at the rules' level.
    """

    name: str
    unit: str
    desired: float
    achieved: float
    low: float
    high: float

    @property
    def ratio(self) -> float:
        """achieved / desired."""
        return self.achieved / self.desired

    @property
    def ratio_interval(self) -> tuple[float, float]:
        """The interval of the ratio."""
        return self.low / self.desired, self.high / self.desired

    def within(self, tolerance: float) -> bool:
        """|ratio − 1| <= tolerance."""
        return bool(abs(self.ratio - 1.0) <= tolerance)

    def as_dict(self, tolerance: float) -> dict[str, Any]:
        lo, hi = self.ratio_interval
        return {"name": self.name, "unit": self.unit, "desired": self.desired, "achieved": self.achieved,
                "interval": [self.low, self.high], "ratio": self.ratio, "ratio_interval": [lo, hi],
                "within_tolerance": self.within(tolerance)}


@dataclass
class Verification:
    """The outcome of :func:`verify`.

    Attributes
    ----------
    exit_code : int
        0 every ratio within tolerance, 3 one is not, 2 refused (``problems`` says why).
    quantities : list of Quantity
    problems : list of str
        Why the record cannot support a fit (empty unless refused).
    notes : list of str
        Axes not flown and the like.
    rotation : dict of AxisFit
    thrust : ThrustFit or None
    curves : dict
        axis → window → (t, measured, fitted, desired model), for the plot.
    rules : VerifyRules
    gravity : float
        g [m/s²] of the vehicle file (the thrust offset is c − g).
    loop : dict
        Per axis fitted: the law's loop as measured (period, dead time, lag, τ [s]; the thrust axis: the held
        velocity's mean age), the actuation's gain (realised / asked angular acceleration, with the vehicle
        file's J) and N̂/N times it (``law_ratio``: the law's own body, had the path delivered what it asked),
        the jackknife's block, and the ratios of the continuous fit, which leaves the loop's delay
        in the body ("as flown").
    """

    exit_code: int
    quantities: list[Quantity] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    rotation: dict[str, AxisFit] = field(default_factory=dict)
    thrust: ThrustFit | None = None
    curves: dict[str, dict[str, tuple[np.ndarray, ...]]] = field(default_factory=dict)
    rules: VerifyRules = field(default_factory=VerifyRules)
    gravity: float = 9.81
    loop: dict[str, dict[str, Any]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: verdict, quantities, fits, problems."""
        tol = self.rules.tolerance
        fits: dict[str, Any] = {a: {"a0_per_s2": f.a0, "a1_per_s": f.a1, "bias_rad": f.bias, "rms_rad": f.rms,
                                    "r_squared": f.r_squared, "windows": len(f.windows)}
                                for a, f in self.rotation.items()}
        if self.thrust is not None:
            f = self.thrust
            fits["thrust"] = {"a_per_s": f.a, "b_per_kg": f.b, "c_m_s2": f.c, "offset_m_s2": f.c - self.gravity,
                              "rms_m_s": f.rms,
                              "r_squared": f.r_squared, "windows": len(f.windows)}
        return {"exit_code": self.exit_code,
                "verdict": {EXIT_OK: "within tolerance", EXIT_FAIL: "outside tolerance",
                            EXIT_REFUSED: "refused: the record cannot support a fit"}[self.exit_code],
                "tolerance": tol, "level": self.rules.level,
                "quantities": [q.as_dict(tol) for q in self.quantities], "fits": fits,
                "problems": self.problems, "notes": self.notes, "loop": self.loop,
                "method": "output error over the step windows of the law's sampled loop with its measured dead time "
                          "and lag (variable projection), jackknife intervals over blocks of neighbouring windows "
                          "(per axis in loop.*.jackknife_block); gauge K_P and k_T as desired (docs/verify.md)"}


def _check(name: str, wins: Sequence[StepWindow], rules: VerifyRules, threshold: float, unit: str) -> list[str]:
    """The problems of one axis's windows."""
    probs = []
    up, down = directions(wins, threshold)
    if up < rules.min_steps or down < rules.min_steps:
        probs.append(f"too few steps on {name}: {up} up and {down} down of more than {threshold:g} {unit} "
                     f"(at least {rules.min_steps} each way)")
    for w in wins:
        if w.saturated > rules.max_saturated:
            probs.append(f"saturation in {w.window.name}: {100 * w.saturated:.0f} % of its setpoints saturated "
                         f"(limit {100 * rules.max_saturated:g} %): smaller steps or a lighter desired body")
        if w.param_set:
            probs.append(f"an in-flight parameter change took effect in {w.window.name}: the body changed mid-step")
    return probs


def verify(record: FlightRecord, desired: DesiredPhysics, mass: float, plant: ThrustPlant,
           rules: VerifyRules | None = None, inertia: np.ndarray | None = None,
           lead: MotorLeadParams | None = None) -> Verification:
    """Check the record, fit every axis it stepped, and compare with ``desired``.

    Parameters
    ----------
    record : FlightRecord
    desired : DesiredPhysics
        The body the flight asked for (diagonal N, K_P, K̄_R are read from the diagonals).
    mass : float
        m [kg], the vehicle file's mass (the law's z_ρ gain is m_d/m).
    plant : ThrustPlant
        The vehicle file's drag per mass, rotor lag and gravity.
    rules : VerifyRules or None
    inertia : array (3, 3) or None
        J [kg m²] of the vehicle file the law converted its torques with: each axis's loop then also says the
        actuation's gain, the angular acceleration realised per one asked (ĝ J, from the timing fit; a
        diagnostic beside the body, not used by the fit or the verdict). None: not said.
    lead : MotorLeadParams or None
        The flight's motor lead (``--motor-lead``) and the vehicle file's rotor lag: a known block of each
        rotational axis's loop (:mod:`offboard.verification.loop`). None: the flight had none.
    """
    rules = rules or VerifyRules()
    res = Verification(EXIT_REFUSED, rules=rules, gravity=plant.gravity)
    wins = {a: step_windows(record, a) for a in (*AXES, "thrust")}
    if not any(wins.values()):
        seen = ", ".join(p or "''" for p in record.phases[:12])
        where = record.source or "the record"
        res.problems.append(f"no step windows (phases verify_<roll|pitch|yaw|thrust>_<k>) in {where}: it has only "
                            f"the phases {seen}; fly offboard verify (or --task verify) to record them")
        return res
    if rules.require_done and DONE_PHASE not in record.phase:
        last = record.phase[-1] if record.phase else ""
        res.problems.append(f"the record ends in phase {last!r} before {DONE_PHASE}: the flight stopped before the "
                            "excitation was complete (a failsafe, an abort, a yield or Ctrl-C)")
    for a, ws in wins.items():
        if not ws:
            res.notes.append(f"{a}: no step windows, not verified")
            continue
        thr = 0.2 * float(np.median([abs(w.step) for w in ws])) if ws else 0.0
        res.problems.extend(_check(a, ws, rules, thr, "N" if a == "thrust" else "rad"))
    if res.problems:
        return res
    for i, a in enumerate(AXES):
        if wins[a]:
            _rotation(res, a, i, record, wins[a], desired, rules, inertia, lead)
    if wins["thrust"]:
        _thrust(res, record, wins["thrust"], desired, mass, plant, rules)
    tol = rules.tolerance
    for q in res.quantities:  # an interval over the whole tolerance band and beyond: no verdict either way
        lo, hi = q.ratio_interval
        if lo < 1.0 - tol and hi > 1.0 + tol:
            res.problems.append(f"{q.name}: the {100 * rules.level:g} % interval of the ratio, [{lo:.3f}, {hi:.3f}], "
                                f"spans the whole ±{100 * tol:g} % band: this record cannot decide; fly more windows "
                                "(--repeats, --thrust-pairs) or larger steps")
    if res.problems:
        res.exit_code = EXIT_REFUSED
        return res
    # The body as flown counts too: a law whose body is right (the fit in its loop) behind a loop slow enough to
    # make the vehicle another body (the continuous fit, the delay left in the body) is not what was asked.
    flown_out = [(k, r) for lp in res.loop.values() for k, r in lp["as_flown"].items() if not abs(r - 1.0) <= tol]
    for k, r in flown_out:
        res.notes.append(f"{k}: as flown (the loop's delay left in the body) {r:.3f} of desired, outside "
                         f"±{100 * tol:g} %: the law's body is as fitted in its loop, but the loop's delay (rate loop, "
                         "link, rotors) makes the vehicle behave as this one")
    within = all(q.within(tol) for q in res.quantities) and not flown_out
    res.exit_code = EXIT_OK if within else EXIT_FAIL
    return res


def _period(ws: Sequence[Window]) -> float:
    return float(np.median(np.concatenate([np.diff(w.t) for w in ws])))


def _rotation(res: Verification, axis: str, i: int, record: FlightRecord, steps: list[StepWindow],
              desired: DesiredPhysics, rules: VerifyRules, inertia: np.ndarray | None = None,
              lead: MotorLeadParams | None = None) -> None:
    n, kp, kr = (float(np.asarray(m)[i, i]) for m in (desired.inertia, desired.stiffness, desired.damping_rot))
    guess = (kp / n, kr / n)
    ws = [w.window for w in steps]
    try:
        measured = rotation_timing(record, axis, steps, lead)
        timing = measured.timing if measured is not None else LoopTiming(_period(ws), lead=lead)
        fit = fit_rotation(ws, guess, timing=timing)
        block = jackknife_block(len(ws))
        se, hw = jackknife(ws, lambda sub: _rot_q(fit_rotation(sub, (fit.a0, fit.a1), timing=timing), kp),
                           _rot_q(fit, kp), rules.level, block)
        flown = _rot_q(fit_rotation(ws, guess), kp)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        res.problems.append(f"{axis}: the fit failed ({exc})")
        return
    res.loop[axis] = {"period_s": timing.period, "dead_time_s": timing.dead_time, "lag_s": timing.lag,
                      "delay_s": timing.delay, "measured": measured is not None,
                      # the motor lead and the rotors' lag, a known block of the loop (None: no lead)
                      "lead": ({"time_constant_s": timing.lead.time_constant,
                                "bandwidth_rad_s": timing.lead.bandwidth_at(timing.period)}
                               if timing.lead is not None else None),
                      "gain": measured.gain if measured is not None else None,
                      "r_squared": measured.r_squared if measured is not None else None,
                      "jackknife_block": block,
                      # realised / asked angular acceleration: a wrong J on the actuator path, a rate loop that
                      # does not deliver what T_r promises on the rates path (docs/verify.md)
                      "actuation_gain": (measured.gain * float(np.asarray(inertia)[i, i])
                                         if measured is not None and inertia is not None else None),
                      "as_flown": {f"N_{axis}": flown[0] / n, f"K_R_{axis}": flown[1] / kr}}
    if measured is None:
        res.notes.append(f"{axis}: no rates or torque in the record to measure the loop's dead time and lag: the "
                         "model is the law sampled and held only")
    est = _rot_q(fit, kp)
    g = res.loop[axis]["actuation_gain"]
    # N̂ with the actuation's gain divided out: the law's own body, had the path delivered what it asked
    res.loop[axis]["law_ratio"] = {f"N_{axis}": est[0] / n * g} if g is not None else None
    ts = settling_time(fit.a0, fit.a1)
    for w in ws:
        if w.t[-1] - w.t[0] < ts:
            res.problems.append(f"{w.name} never settled: the fitted {axis} body needs {ts:.2f} s to come within 5 % "
                                f"of a step, the window lasted {w.t[-1] - w.t[0]:.2f} s")
    res.rotation[axis] = fit
    res.quantities.append(Quantity(f"N_{axis}", "kg m^2", n, est[0], est[0] - hw[0], est[0] + hw[0]))
    res.quantities.append(Quantity(f"K_R_{axis}", "N m s/rad", kr, est[1], est[1] - hw[1], est[1] + hw[1]))
    want = simulate_rotation(ws, *guess, timing=timing)
    res.curves[axis] = {w: (*fit.curves[w], want[w]) for w in fit.windows}
    del se


def _rot_q(fit: AxisFit, kp: float) -> np.ndarray:
    """(N̂, K̂_R) in the gauge K̂_P = K_P."""
    return np.array([kp / fit.a0, kp * fit.a1 / fit.a0])


def _thrust(res: Verification, record: FlightRecord, steps: list[StepWindow], desired: DesiredPhysics,
            mass: float, plant: ThrustPlant, rules: VerifyRules) -> None:
    kt, md = desired.damping_thrust, desired.mass
    guess = kt / md
    ws = [w.window for w in steps]
    try:
        timing = thrust_timing(record, steps) or LoopTiming(_period(ws))
        fit = fit_thrust(ws, guess, plant, timing=timing)
        block = jackknife_block(len(ws))
        _, hw = jackknife(ws, lambda sub: _thrust_q(fit_thrust(sub, fit.a, plant, timing=timing), kt),
                          _thrust_q(fit, kt), rules.level, block)
        flown = _thrust_q(fit_thrust(ws, guess, plant), kt)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        res.problems.append(f"thrust: the fit failed ({exc})")
        return
    est = _thrust_q(fit, kt)
    if not (est[1] > 0.0 and math.isfinite(est[1])):
        res.problems.append(f"thrust: the fitted z_rho gain b = {fit.b:.4g} 1/kg is not positive: the z_rho steps "
                            "did not move the vehicle along thrust as a force would")
        return
    res.thrust = fit
    res.loop["thrust"] = {"period_s": timing.period, "velocity_age_s": timing.dead_time, "jackknife_block": block,
                          "as_flown": {"m_d": flown[0] / md, "m_thrust": flown[1] / mass}}
    res.quantities.append(Quantity("m_d", "kg", md, est[0], est[0] - hw[0], est[0] + hw[0]))
    res.quantities.append(Quantity("m_thrust", "kg", mass, est[1], est[1] - hw[1], est[1] + hw[1]))
    want = simulate_thrust(ws, guess, plant, timing=timing)
    res.curves["thrust"] = {w: (*fit.curves[w], want[w]) for w in fit.windows}


def _thrust_q(fit: ThrustFit, kt: float) -> np.ndarray:
    """(m̂_d = k̄_T/â, 1/b̂) [kg] in the gauge k̂_T = k̄_T."""
    return np.array([kt / fit.a, 1.0 / fit.b if fit.b != 0.0 else math.inf])
