"""A batched simulator for the scenarios: plant, contact and law evaluated for many cases at once.

:func:`run_batch` runs many single cases of :mod:`sim.scenarios` (each a :class:`~sim.scenarios.Scenario` and
one of its :class:`~sim.scenarios.Case`) as one vectorised closed loop: every numpy array holds one value per
case, so a step of 500 cases costs less than twice a step of 8 (fig6, 10 s at 1 kHz, on the shared 2-core machine
of docs/sweep.md: 6.7 s for 250 cases and 7.7 s for 500 in one process, against 0.24 s for *one* case through
:func:`sim.scenarios.run_case`).

What it computes is what :func:`sim.closed_loop.simulate` computes in sampled mode for the scenario runner, case
by case:

* the plant: the quaternion rigid body of :mod:`sim.rigid_body` with the same RK4 (the same expressions in the
  same order as ``_rk4_held``), ``physics_substeps`` steps per control period, the quaternion renormalised;
* the external wrench at every RK4 stage: the tool-tip contact of :class:`sim.contact.ToolContact` (flat or rough
  ceiling, friction on the tip's or the CoG's x velocity) plus the scenario's :class:`~sim.wrenches.WrenchPulse`
  wrenches;
* the law: :class:`sim.batch_law.BatchLaw`, the closed form of :class:`offboard.physics.idapbc.IdaPbcController`,
  fed as the app's control cycle feeds it with the ideal output adapter and the fixed-input task (ZYX Euler angles
  of the sampled quaternion, the known wrench at the sample or zeros), its (ρ, τ̄) held over the period;
* the cycle's verdicts: a sample in the Euler guard band (Remark 2) fails safe, a non-finite output or state
  diverges; such a case stops there and is reported with the time and reason (the others go on);
* the metrics: the scenario runner's own functions (:func:`sim.scenarios.run_case`), on the series they read.

Equality with the single-case runner (tests/sim/test_batch.py): states within 1e-9, metrics equal (event times
within one control step). A scenario this does not cover (``continuous = true``, scripted wrenches other than
pulses, no contact with a contact kind) is named by :func:`unbatchable` and left to the single-case runner.

Frames and units as :mod:`sim.rigid_body`: world NED, body FRD, SI.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.physics.rotations import euler_from_quat
from sim import scenarios as _scn
from sim.batch_law import BatchLaw
from sim.closed_loop import ClosedLoopResult
from sim.contact import FlatCeiling, RoughCeiling
from sim.scenarios import Case, Scenario
from sim.wrenches import WrenchPulse, WrenchSum

__all__ = ["BatchCaseResult", "run_batch", "structure_key", "unbatchable"]

ProgressFn = Callable[[float], None]
"""``progress(fraction)``: the share [0, 1] of the batch's control steps done."""


@dataclass
class BatchCaseResult:
    """One case of a batch: what :func:`sim.scenarios.run_case` returns for it, or its error.

    Attributes
    ----------
    label : str
    params : dict
        As :attr:`sim.scenarios.CaseResult.params`.
    metrics : dict
        As :attr:`sim.scenarios.CaseResult.metrics` (empty when ``error`` is set).
    notes : list of str
    error : str or None
        Why the case stopped (diverged, failed safe), with the simulated time.
    error_kind : str or None
        ``"diverged"`` or ``"failsafe"``.
    states : (n + 1, 13) array or None
        Position, velocity, quaternion (w, x, y, z), rates at every control sample (only with ``keep_states``).
    """

    label: str
    params: dict[str, Any]
    metrics: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    error: str | None = None
    error_kind: str | None = None
    states: np.ndarray | None = None


def _pulses(scn: Scenario) -> tuple[WrenchPulse, ...] | None:
    """The scripted wrenches as pulses, or None if any is of another kind."""
    w = scn.scripted
    if w is None:
        return ()
    parts = w.parts if isinstance(w, WrenchSum) else (w,)
    if all(isinstance(p, WrenchPulse) for p in parts):
        return tuple(parts)  # type: ignore[arg-type]
    return None


def unbatchable(scn: Scenario) -> str | None:
    """Why the scenario cannot run batched (None: it can)."""
    if scn.continuous:
        return "continuous = true (the law inside the integrator) is run case by case"
    if _pulses(scn) is None:
        return "scripted wrenches other than pulses are run case by case"
    if scn.contact is not None and not isinstance(scn.contact.ceiling, FlatCeiling | RoughCeiling):
        return "a ceiling other than flat or rough is run case by case"
    return None


def structure_key(scn: Scenario) -> tuple[Any, ...]:
    """Cases with the same key can share one batch (same kind, timing, contact model and number of pulses)."""
    c = scn.contact
    contact = None if c is None else (type(c.ceiling).__name__, c.params.friction_velocity)
    pulses = _pulses(scn)
    return (scn.kind, scn.duration, scn.control_dt, scn.physics_substeps, contact,
            -1 if pulses is None else len(pulses))


class _Contact:
    """:meth:`sim.contact.ToolContact.wrench_flat` for every case: (f_e world NED, τ_e body FRD) arrays."""

    def __init__(self, scns: Sequence[Scenario]) -> None:
        cs = [s.contact for s in scns]
        assert all(c is not None for c in cs)
        self.d = np.array([c.params.tool_offset for c in cs]).T.copy()  # type: ignore[union-attr]
        self.k = np.array([c.params.stiffness for c in cs])  # type: ignore[union-attr]
        self.mu = np.array([c.params.friction for c in cs])  # type: ignore[union-attr]
        self.tip = cs[0].params.friction_velocity == "tip"  # type: ignore[union-attr]
        ceil = [c.ceiling for c in cs]  # type: ignore[union-attr]
        self.height = np.array([x.height for x in ceil])
        self.zero = np.zeros(len(cs))
        self.rough = isinstance(ceil[0], RoughCeiling)
        if self.rough:
            self.bulge_x = np.array([x.bulge_x for x in ceil])
            self.dent_x = np.array([x.dent_x for x in ceil])
            self.amp = np.array([x.amplitude for x in ceil])
            self.hw = np.array([x.half_width for x in ceil])

    def surface(self, x: np.ndarray) -> np.ndarray:
        """p_z(x) [m] of each case's ceiling at world x [m] (:class:`~sim.contact.RoughCeiling` vectorised)."""
        if not self.rough:
            return self.height
        w = self.hw
        u = x - self.bulge_x
        ub = (-w < u) & (u < w)
        v = x - self.dent_x
        ud = (-w < v) & (v < w)
        bump = np.where(ub, self.amp * 0.5 * (1.0 + np.cos(math.pi * u / w)), 0.0)
        dent = np.where(ud & ~ub, self.amp * 0.5 * (1.0 + np.cos(math.pi * v / w)), 0.0)
        return np.where(ub, self.height + bump, np.where(ud, self.height - dent, self.height))

    def __call__(self, y: np.ndarray, rows: bool = False,
                 ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], np.ndarray, np.ndarray | None]:
        """Wrench at the 13 × n states ``y``; also the gap t_z − p_z [m] and (with ``rows``) the row
        (r20, r21, r22) of R."""
        px, pz, vx = y[0], y[2], y[3]
        w, x, yq, z = y[6], y[7], y[8], y[9]
        wp, wq, wr = y[10], y[11], y[12]
        d0, d1, d2 = self.d
        r20 = 2.0 * (x * z - w * yq)
        r21 = 2.0 * (yq * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + yq * yq)
        tz = pz + r20 * d0 + r21 * d1 + r22 * d2
        r00 = 1.0 - 2.0 * (yq * yq + z * z)
        r01 = 2.0 * (x * yq - w * z)
        r02 = 2.0 * (x * z + w * yq)
        surf = self.surface(px + r00 * d0 + r01 * d1 + r02 * d2) if self.rough else self.height
        gap = tz - surf
        # In contact (t_z <= p_z) f_z = k (p_z - t_z) >= 0; out of it the scalar model returns zeros: f_z is then
        # negative, so the maximum is the same; f_x is masked; τ_e = d × (Rᵀ f) is then 0 from f = 0.
        fz = np.maximum(self.k * (surf - tz), 0.0)
        if self.tip:
            vx = vx + r00 * (wq * d2 - wr * d1) + r01 * (wr * d0 - wp * d2) + r02 * (wp * d1 - wq * d0)
        fx = np.where(gap <= 0.0, -self.mu * vx, 0.0)
        b0 = r00 * fx + r20 * fz
        b1 = r01 * fx + r21 * fz
        b2 = r02 * fx + r22 * fz
        f = (fx, self.zero, fz)
        e = (d1 * b2 - d2 * b1, d2 * b0 - d0 * b2, d0 * b1 - d1 * b0)
        return f, e, gap, (np.stack((r20, r21, r22)) if rows else None)


class _Pulses:
    """The scenarios' :class:`~sim.wrenches.WrenchPulse` wrenches, pulse ``j`` of every case at once."""

    def __init__(self, scns: Sequence[Scenario]) -> None:
        per = [_pulses(s) for s in scns]
        self.count = len(per[0]) if per[0] else 0
        self.start = [np.array([p[j].start for p in per]) for j in range(self.count)]  # type: ignore[index]
        self.end = [np.array([p[j].start + p[j].duration for p in per]) for j in range(self.count)]  # type: ignore
        self.f = [np.array([p[j].force_world for p in per]).T.copy() for j in range(self.count)]  # type: ignore
        self.e = [np.array([p[j].torque_body for p in per]).T.copy() for j in range(self.count)]  # type: ignore

    def add(self, t: float, f: list[np.ndarray], e: list[np.ndarray]) -> None:
        """Add every pulse active at time ``t`` [s] (``start <= t < start + duration``) to ``f`` and ``e``."""
        for j in range(self.count):
            on = (self.start[j] <= t) & (t < self.end[j])
            if not on.any():
                continue
            for i in range(3):
                f[i] = f[i] + np.where(on, self.f[j][i], 0.0)
                e[i] = e[i] + np.where(on, self.e[j][i], 0.0)


class _Plant:
    """The rigid bodies: constants of :class:`sim.rigid_body.RigidBody` per case, RK4 as ``_rk4_held``."""

    def __init__(self, scns: Sequence[Scenario]) -> None:
        ps = [s.body for s in scns]
        self.im = np.array([1.0 / p.mass for p in ps])
        self.g = np.array([p.gravity for p in ps])
        self.drag = np.array([p.drag for p in ps]).T.copy()
        self.J = np.array([p.inertia for p in ps]).transpose(1, 2, 0).copy()
        self.Ji = np.array([p.inertia_inverse for p in ps]).transpose(1, 2, 0).copy()
        diag = np.ones(len(ps), bool)
        for i in range(3):
            for j in range(3):
                if i != j:
                    diag &= (self.J[i, j] == 0.0) & (self.Ji[i, j] == 0.0)
        self.diag = bool(diag.all())

    def deriv(self, y: np.ndarray, rho: np.ndarray, u: Sequence[np.ndarray], f: Sequence[np.ndarray],
              e: Sequence[np.ndarray], k: np.ndarray) -> None:
        """The 13 state derivatives at ``y`` into ``k`` (both 13 × n)."""
        vx, vy, vz = y[3], y[4], y[5]
        qw, qx, qy, qz = y[6], y[7], y[8], y[9]
        wp, wq, wr = y[10], y[11], y[12]
        b0 = 2.0 * (qx * qz + qw * qy)
        b1 = 2.0 * (qy * qz - qw * qx)
        b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
        J, Ji = self.J, self.Ji
        if self.diag:
            h0, h1, h2 = J[0, 0] * wp, J[1, 1] * wq, J[2, 2] * wr
        else:
            h0 = J[0, 0] * wp + J[0, 1] * wq + J[0, 2] * wr
            h1 = J[1, 0] * wp + J[1, 1] * wq + J[1, 2] * wr
            h2 = J[2, 0] * wp + J[2, 1] * wq + J[2, 2] * wr
        m0 = u[0] + e[0] - (wq * h2 - wr * h1)
        m1 = u[1] + e[1] - (wr * h0 - wp * h2)
        m2 = u[2] + e[2] - (wp * h1 - wq * h0)
        im, drag = self.im, self.drag
        k[0:3] = y[3:6]
        k[3] = im * (-rho * b0 - drag[0] * vx + f[0])
        k[4] = im * (-rho * b1 - drag[1] * vy + f[1])
        k[5] = im * (-rho * b2 - drag[2] * vz + f[2]) + self.g
        k[6] = -0.5 * (qx * wp + qy * wq + qz * wr)
        k[7] = 0.5 * (qw * wp + qy * wr - qz * wq)
        k[8] = 0.5 * (qw * wq + qz * wp - qx * wr)
        k[9] = 0.5 * (qw * wr + qx * wq - qy * wp)
        if self.diag:
            k[10] = Ji[0, 0] * m0
            k[11] = Ji[1, 1] * m1
            k[12] = Ji[2, 2] * m2
        else:
            k[10] = Ji[0, 0] * m0 + Ji[0, 1] * m1 + Ji[0, 2] * m2
            k[11] = Ji[1, 0] * m0 + Ji[1, 1] * m1 + Ji[1, 2] * m2
            k[12] = Ji[2, 0] * m0 + Ji[2, 1] * m1 + Ji[2, 2] * m2


def _euler(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`offboard.physics.rotations.euler_from_quat` of every case's quaternion (s[6:10])."""
    w, x, y, z = s[6], s[7], s[8], s[9]
    n = w * w + x * x + y * y + z * z
    k = 2.0 / n
    sinp = np.clip(k * (w * y - z * x), -1.0, 1.0)
    return (np.arctan2(k * (w * x + y * z), 1.0 - k * (x * x + y * y)), np.arcsin(sinp),
            np.arctan2(k * (w * z + x * y), 1.0 - k * (y * y + z * z)))


# The series each kind's metrics read (the rest of a ClosedLoopResult is not kept: NaN, so a metric that read it
# would show it; tests/sim/test_batch.py compares every metric with the single-case runner's).
_SERIES = {
    "fall": ("thrust", "hamiltonian"),
    "impulse": ("thrust", "roll", "pitch", "yaw", "torque_x", "tau_x"),
    "contact": ("thrust", "pitch", "gap", "tip_vz"),
}


def run_batch(items: Sequence[tuple[Scenario, Case]], *, progress: ProgressFn | None = None,
              keep_states: bool = False) -> list[BatchCaseResult]:
    """Run single scenario cases as one batch; cases of different structure run as separate batches.

    Parameters
    ----------
    items : sequence of (Scenario, Case)
        Each a validated scenario (:func:`sim.scenarios.load_scenario`) and one of its cases.
    progress : callable, optional
        ``progress(fraction)`` now and then (every 500 control steps and at the end of each batch).
    keep_states : bool
        Keep every case's 13 states at every sample (memory: 104 bytes per sample and case; for tests).

    Returns
    -------
    list of BatchCaseResult
        In the order of ``items``.

    Raises
    ------
    ValueError
        If a scenario cannot run batched (:func:`unbatchable` says why).
    """
    for scn, _ in items:
        why = unbatchable(scn)
        if why is not None:
            raise ValueError(f"scenario {scn.name}: {why}")
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, (scn, _) in enumerate(items):
        groups.setdefault(structure_key(scn), []).append(i)
    total = sum(round(items[g[0]][0].duration / items[g[0]][0].control_dt) * len(g) for g in groups.values())
    done = 0
    out: list[BatchCaseResult | None] = [None] * len(items)
    for idx in groups.values():
        n_steps = round(items[idx[0]][0].duration / items[idx[0]][0].control_dt)
        base = done

        def sub(frac: float, base: int = base, size: int = n_steps * len(idx)) -> None:
            if progress is not None:
                progress((base + frac * size) / total)

        res = _run_group([items[i] for i in idx], sub, keep_states)
        for i, r in zip(idx, res, strict=True):
            out[i] = r
        done += n_steps * len(idx)
    return out  # type: ignore[return-value]


def _run_group(items: Sequence[tuple[Scenario, Case]], progress: ProgressFn, keep_states: bool,
               ) -> list[BatchCaseResult]:
    scns = [s for s, _ in items]
    cases = [c for _, c in items]
    s0 = scns[0]
    B = len(items)
    dt = s0.control_dt
    nsub = s0.physics_substeps
    n = max(1, round(s0.duration / dt))
    h = dt / nsub
    hh = 0.5 * h
    h6 = h / 6.0
    law = BatchLaw([s.vehicle for s in scns], [c.desired for c in cases], [c.z for c in cases])
    plant = _Plant(scns)
    contact = _Contact(scns) if s0.contact is not None else None
    pulses = _Pulses(scns)
    known = np.array([c.known_wrench for c in cases])
    all_known = bool(known.all())
    zero = np.zeros(B)

    X = np.array([s.initial.as_flat() for s in scns]).T.copy()  # (13, B) flat states
    alive = np.ones(B, bool)
    stop_t = np.full(B, math.nan)
    stop_kind: list[str | None] = [None] * B
    keep = _SERIES[s0.kind]
    series = {name: np.full((n + 1, B), math.nan) for name in keep}
    first = X.copy()
    states = np.full((n + 1, 13, B), math.nan) if keep_states else None
    K = np.empty((13, B))
    S = np.empty((13, B))
    Y = np.empty((13, B))
    t_start = 0.0

    def wrench(t: float, y: np.ndarray, rows: bool = False,
               ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray | None, np.ndarray | None]:
        if contact is not None:
            f, e, gap, rows = contact(y, rows)
            fl, el = list(f), list(e)
        else:
            fl, el, gap, rows = [zero, zero, zero], [zero, zero, zero], None, None
        if pulses.count:
            pulses.add(t, fl, el)
        return fl, el, gap, rows

    last = X.copy()
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):  # a diverging case: no warnings
        for k in range(n + 1):
            t = t_start if k == 0 else t_start + k * dt
            fe, te, gap, rows = wrench(t, X, True)
            phi, theta, psi = _euler(X)
            if all_known:
                lf, le = fe, te
            else:
                lf = [np.where(known, v, 0.0) for v in fe]
                le = [np.where(known, v, 0.0) for v in te]
            out = law.step(X[0], X[1], X[2], X[3], X[4], X[5], phi, theta, psi, X[10], X[11], X[12], *lf, *le)
            bad_f = ~out.finite & alive  # the law refuses a non-finite output before the cycle looks at the guard
            bad_g = out.in_guard & alive & ~bad_f
            if bad_g.any() or bad_f.any():
                for i in np.nonzero(bad_g)[0]:
                    stop_kind[i] = (f"failsafe:attitude pitch {math.degrees(theta[i]):.0f} deg in the Euler guard "
                                    "band (Remark 2)")
                for i in np.nonzero(bad_f)[0]:
                    stop_kind[i] = "diverged:non-finite controller output"
                stopped = bad_g | bad_f
                stop_t[stopped] = t
                alive &= ~stopped
            rec = {"thrust": out.thrust}
            if "pitch" in keep:
                rec["pitch"] = theta
            if "roll" in keep:
                rec["roll"], rec["yaw"] = phi, psi
                rec["torque_x"], rec["tau_x"] = out.torque[0], out.tau[0]
            if "hamiltonian" in keep:
                rec["hamiltonian"] = out.hamiltonian
            if gap is not None:
                rec["gap"] = gap
                rec["tip_vz"] = _tip_vz(X, contact, rows)  # type: ignore[arg-type]
            for name in keep:
                series[name][k] = rec[name]
            if states is not None:
                states[k] = X
            if k == n:
                break
            if alive.all():
                rho, u = out.thrust, list(out.torque)
            else:  # a stopped case is held where it stopped, with no input: the others go on
                X[:, ~alive] = last[:, ~alive]
                rho = np.where(alive, out.thrust, 0.0)
                u = [np.where(alive, v, 0.0) for v in out.torque]
            last[:] = X
            ts = t
            for j in range(nsub):
                if j:
                    fe, te, _, _ = wrench(ts, X)
                _rk4(plant, X, ts, h, hh, h6, rho, u, fe, te, wrench, K, S, Y)
                ts = ts + h
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(X.sum(axis=0))
            newly = alive & ~ok
            if newly.any():
                for i in np.nonzero(newly)[0]:
                    stop_kind[i] = "diverged:rigid body state became non-finite (inputs or step size too large)"
                stop_t[newly] = t  # the time of the step that failed, as the plant reports it
                alive &= ~newly
                X[:, newly] = last[:, newly]
            if k % 500 == 499:
                progress((k + 1) / n)
    progress(1.0)
    t_axis = np.array([t_start] + [t_start + k * dt for k in range(1, n + 1)])
    return [_case_result(scns[i], cases[i], i, t_axis, series, first[:, i], X[:, i], stop_kind[i], stop_t[i],
                         None if states is None else states[:, :, i]) for i in range(B)]


def _tip_vz(s: np.ndarray, contact: _Contact, rows: np.ndarray) -> np.ndarray:
    """Vertical tool-tip speed [m/s] (world NED) at the states ``s``: ``v_z + (R (ω × d))_z``."""
    d0, d1, d2 = contact.d
    wp, wq, wr = s[10], s[11], s[12]
    r20, r21, r22 = rows
    return s[5] + (r20 * (wq * d2 - wr * d1) + r21 * (wr * d0 - wp * d2) + r22 * (wp * d1 - wq * d0))


def _rk4(plant: _Plant, X: np.ndarray, t: float, h: float, hh: float, h6: float, rho: np.ndarray,
         u: Sequence[np.ndarray], fe: Sequence[np.ndarray], te: Sequence[np.ndarray],
         wrench: Callable[[float, np.ndarray], tuple[list[np.ndarray], list[np.ndarray], Any, Any]],
         K: np.ndarray, S: np.ndarray, Y: np.ndarray) -> None:
    """One RK4 step of every case in place (``_rk4_held``'s order: weights summed, stage states from ``X``)."""
    y = X
    for stage, (ts, wgt, a) in enumerate(((t, 1.0, hh), (t + hh, 2.0, hh), (t + hh, 2.0, h), (t + h, 1.0, 0.0))):
        if stage:
            fe, te, _, _ = wrench(ts, y)
        plant.deriv(y, rho, u, fe, te, K)
        if stage == 0:
            S[:] = K
        else:
            S += wgt * K
        if a:
            np.multiply(K, a, out=Y)
            Y += X
            y = Y
    X += h6 * S
    q = X[6:10]
    nrm = 1.0 / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q *= nrm


def _case_result(scn: Scenario, case: Case, i: int, t: np.ndarray, series: dict[str, np.ndarray],
                 first: np.ndarray, final: np.ndarray, stop: str | None, stop_t: float,
                 states: np.ndarray | None) -> BatchCaseResult:
    params = _scn._case_params(scn, case)
    if stop is not None:
        kind, reason = stop.split(":", 1)
        msg = (f"scenario {scn.name} [{case.label}]: the control cycle failed safe at t = {stop_t:.4g} s: {reason} "
               "(the app would stop commanding here)" if kind == "failsafe" else
               f"scenario {scn.name} [{case.label}]: the closed loop diverged at t = {stop_t:.4g} s ({reason}): "
               "raise m_d / N or shorten control_dt")
        return BatchCaseResult(case.label, params, error=msg, error_kind=kind, states=states)
    res = _sparse_result(t, series, i, first, final)
    if scn.kind == "fall":
        metrics = _scn._fall_metrics(scn, case, res)
    elif scn.kind == "impulse":
        metrics = _scn._impulse_metrics(scn, case, res)
    else:
        assert scn.contact is not None
        gap = series["gap"][:, i]
        inside = gap <= 0.0
        pen = np.where(inside, -gap, 0.0)
        c = {"gap": gap, "in_contact": inside, "penetration": pen, "tip_vz": series["tip_vz"][:, i],
             "force_z": scn.contact.params.stiffness * pen}
        metrics = _scn._contact_metrics(scn, case, res, c)
    metrics.update(_scn._thrust_metrics(scn, res))
    metrics["pitch_guard_hit"] = bool(res.in_guard.any())
    return BatchCaseResult(case.label, params, metrics, _scn._case_notes(scn, metrics), states=states)


def _sparse_result(t: np.ndarray, series: dict[str, np.ndarray], i: int, first: np.ndarray,
                   final: np.ndarray) -> ClosedLoopResult:
    """A :class:`ClosedLoopResult` with the series the metrics read; first and last states; NaN elsewhere."""
    m = len(t)

    def nan(*shape: int) -> np.ndarray:
        return np.full((m, *shape), math.nan)

    def col(name: str) -> np.ndarray:
        return series[name][:, i] if name in series else nan()

    pos, vel, quat, rates = nan(3), nan(3), nan(4), nan(3)
    for arr, sl in ((pos, slice(0, 3)), (vel, slice(3, 6)), (quat, slice(6, 10)), (rates, slice(10, 13))):
        arr[0], arr[-1] = first[sl], final[sl]
    euler = nan(3)
    euler[0], euler[-1] = euler_from_quat(tuple(first[6:10])), euler_from_quat(tuple(final[6:10]))
    for j, name in enumerate(("roll", "pitch", "yaw")):
        if name in series:
            euler[:, j] = series[name][:, i]
    torque, tau = nan(3), nan(3)
    torque[:, 0], tau[:, 0] = col("torque_x"), col("tau_x")
    return ClosedLoopResult(t=t, position=pos, velocity=vel, quaternion=quat, euler=euler, rates=rates,
                            thrust=col("thrust"), torque=torque, tau=tau, force_ext=nan(3), torque_ext=nan(3),
                            hamiltonian=col("hamiltonian"), dissipation=nan(), power_z=nan(), power_ext=nan(),
                            in_guard=np.zeros(m, bool))
