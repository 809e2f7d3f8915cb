"""The paper's experiments (Sec. V, Figs. 3, 4, 6, 7) as scenario files, a runner, metrics and a CLI.

Usage (``offboard scenario ...`` dispatches here)::

    offboard scenario NAME [--out DIR] [--json] [--no-plot] [--desired-mass M] [--desired-inertia a,b,c]
                           [--duration S]

``NAME`` is ``fig3``, ``fig4``, ``fig6``, ``fig7`` (files in ``config/scenarios/``) or the path of a scenario
TOML file. Writes ``DIR/NAME.png`` laid out like the paper's figure and, with ``--json``, prints per case its
parameters and metrics. ``--desired-mass`` / ``--desired-inertia`` run one case (the first of the file with
these values substituted). Bad arguments or parameters print a message and return exit code 2.

Scenario file (TOML; every key is checked, a misspelt key is an error)::

    name, title, kind = "fall" | "impulse" | "contact", duration [s], control_dt [s], physics_substeps,
    continuous (bool), known_wrench (bool: the controller is told the external wrench, as in the paper)
    [vehicle]   file (vehicle TOML, relative to the scenario file), and overrides mass [kg], drag [N s/m],
                gravity [m/s^2], k_d [1/s]
    [initial]   position [m], velocity [m/s] (world NED), euler [rad] (ZYX), rates [rad/s] (body FRD)
    [desired]   mass, inertia, stiffness, damping_thrust, damping_rot, attitude (see DesiredPhysics), z
    [[case]]    label and any [desired] key overriding it
    [contact]   tool_offset, stiffness, friction, friction_velocity; [contact.ceiling] kind = "flat" | "rough"
                and the FlatCeiling / RoughCeiling fields
    [[wrench]]  scripted external wrenches (sim.wrenches.wrench_from_table)

For the bench: ``run_case("fig6", 0)`` runs the bench case (m_d = 0.5 kg, N = I, 10 s at 1 kHz) and returns a
:class:`CaseResult` with the metrics and the time series.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.airframe import load_airframe
from offboard.physics.idapbc import IdaPbcController
from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams, as_matrix3, check_compatible
from sim.closed_loop import ClosedLoopResult, simulate
from sim.contact import ContactParams, FlatCeiling, RoughCeiling, ToolContact
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams, WrenchFunction
from sim.wrenches import WrenchPulse, sum_wrenches, wrench_from_table

__all__ = [
    "SCENARIO_DIR",
    "SCENARIO_NAMES",
    "Case",
    "CaseResult",
    "Scenario",
    "load_scenario",
    "main",
    "run_case",
    "run_scenario",
]

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "config" / "scenarios"
SCENARIO_NAMES = ("fig3", "fig4", "fig6", "fig7")
KINDS = ("fall", "impulse", "contact")

_TOP_KEYS = {"name", "title", "kind", "duration", "control_dt", "physics_substeps", "continuous", "known_wrench",
             "vehicle", "initial", "desired", "case", "contact", "wrench", "notes"}
_VEHICLE_KEYS = {"file", "mass", "drag", "gravity", "k_d"}
_INITIAL_KEYS = {"position", "velocity", "euler", "rates"}
_DESIRED_KEYS = {"mass", "inertia", "stiffness", "damping_thrust", "damping_rot", "attitude", "z"}
_CASE_KEYS = _DESIRED_KEYS | {"label"}
_CONTACT_KEYS = {"tool_offset", "stiffness", "friction", "friction_velocity", "ceiling"}
_CEILING_KEYS = {
    "flat": {"kind", "height"},
    "rough": {"kind", "height", "bulge_x", "dent_x", "amplitude", "half_width"},
}


def _check_keys(where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where} must be a table, got {table!r}")
    unknown = set(table) - allowed
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")


def _number(where: str, v: Any, *, positive: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{where} must be a number, got {v!r}") from None
    if not math.isfinite(f) or (positive and f <= 0.0):
        raise ParameterError(f"{where} must be finite{' and > 0' if positive else ''}, got {v!r}")
    return f


@dataclass(frozen=True)
class Case:
    """One curve of a figure: a desired body, the high-level input z, and a label."""

    label: str
    desired: DesiredPhysics
    z: tuple[float, float, float, float]


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario file (see the module docstring for the format)."""

    name: str
    title: str
    kind: str
    duration: float
    control_dt: float
    physics_substeps: int
    continuous: bool
    known_wrench: bool
    vehicle: VehicleParams
    body: RigidBodyParams
    initial: BodyState
    cases: tuple[Case, ...]
    contact: ToolContact | None = None
    scripted: WrenchFunction | None = None
    pulses: tuple[WrenchPulse, ...] = ()
    source: str = "<dict>"
    notes: str = ""

    def wrench(self) -> WrenchFunction | None:
        """The plant's external wrench: contact plus scripted wrenches (drag is in :attr:`body`)."""
        return sum_wrenches(self.contact, self.scripted)


def _desired(where: str, d: Mapping[str, Any]) -> tuple[DesiredPhysics, tuple[float, float, float, float]]:
    missing = {"mass", "inertia", "stiffness", "damping_thrust", "damping_rot"} - set(d)
    if missing:
        raise ParameterError(f"{where}: missing desired-physics key(s) {sorted(missing)} (give them in [desired])")
    des = DesiredPhysics(
        mass=d["mass"],
        inertia=d["inertia"],
        stiffness=d["stiffness"],
        damping_thrust=d["damping_thrust"],
        damping_rot=d["damping_rot"],
        attitude=tuple(d.get("attitude", (0.0, 0.0, 0.0))),
    )
    z = d.get("z", (0.0, 0.0, 0.0, 0.0))
    try:
        zt = tuple(float(v) for v in z)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: z must be 4 numbers (z_rho [N], z_tau [rad/s^2] x 3), got {z!r}") from None
    if len(zt) != 4 or not all(math.isfinite(v) for v in zt):
        raise ParameterError(f"{where}: z must be 4 finite numbers (z_rho [N], z_tau [rad/s^2] x 3), got {z!r}")
    return des, zt  # type: ignore[return-value]


def _ceiling(table: Mapping[str, Any]) -> FlatCeiling | RoughCeiling:
    kind = table.get("kind", "flat")
    if kind not in _CEILING_KEYS:
        raise ParameterError(f"[contact.ceiling] kind must be 'flat' or 'rough', got {kind!r}")
    _check_keys("[contact.ceiling]", table, _CEILING_KEYS[kind])
    args = {k: _number(f"[contact.ceiling] {k}", v) for k, v in table.items() if k != "kind"}
    return FlatCeiling(**args) if kind == "flat" else RoughCeiling(**args)


def _parse(data: Mapping[str, Any], source: str, base_dir: Path) -> Scenario:
    _check_keys(f"{source}", data, _TOP_KEYS)
    kind = data.get("kind")
    if kind not in KINDS:
        raise ParameterError(f"{source}: kind must be one of {list(KINDS)}, got {kind!r}")
    veh = data.get("vehicle", {})
    _check_keys(f"{source} [vehicle]", veh, _VEHICLE_KEYS)
    af = load_airframe(base_dir / veh.get("file", "../vehicles/quad_x.toml"))
    mass = _number("[vehicle] mass", veh.get("mass", af.mass), positive=True)
    gravity = _number("[vehicle] gravity", veh.get("gravity", af.gravity), positive=True)
    k_d = _number("[vehicle] k_d", veh.get("k_d", af.k_d), positive=True)
    vehicle = VehicleParams(mass, af.inertia, k_d, gravity)
    body = RigidBodyParams(mass, af.inertia, tuple(veh.get("drag", af.drag)), gravity)

    ini = data.get("initial", {})
    _check_keys(f"{source} [initial]", ini, _INITIAL_KEYS)
    try:
        initial = BodyState.from_euler(
            tuple(ini.get("position", (0.0, 0.0, 0.0))),
            tuple(ini.get("velocity", (0.0, 0.0, 0.0))),
            tuple(ini.get("euler", (0.0, 0.0, 0.0))),
            tuple(ini.get("rates", (0.0, 0.0, 0.0))),
        )
    except ValueError as exc:
        raise ParameterError(f"{source} [initial]: {exc}") from None

    shared = data.get("desired", {})
    _check_keys(f"{source} [desired]", shared, _DESIRED_KEYS)
    case_tables = data.get("case", [])
    if not case_tables:
        raise ParameterError(f"{source}: needs at least one [[case]]")
    cases = []
    for i, ct in enumerate(case_tables):
        _check_keys(f"{source} [[case]] #{i + 1}", ct, _CASE_KEYS)
        merged = {**shared, **{k: v for k, v in ct.items() if k != "label"}}
        des, z = _desired(f"{source} [[case]] #{i + 1}", merged)
        try:
            check_compatible(vehicle, des)
        except ParameterError as exc:
            raise ParameterError(f"{source} [[case]] #{i + 1}: {exc}") from None
        cases.append(Case(str(ct.get("label", f"case {i + 1}")), des, z))

    contact = None
    if "contact" in data:
        ctab = data["contact"]
        _check_keys(f"{source} [contact]", ctab, _CONTACT_KEYS)
        params = ContactParams(
            tool_offset=tuple(ctab.get("tool_offset", (0.2, 0.0, -0.2))),
            stiffness=ctab.get("stiffness", 2000.0),
            friction=ctab.get("friction", 0.1),
            friction_velocity=ctab.get("friction_velocity", "tip"),
        )
        contact = ToolContact(params, _ceiling(ctab.get("ceiling", {})))
    elif kind == "contact":
        raise ParameterError(f"{source}: kind 'contact' needs a [contact] table")

    wtabs = data.get("wrench", [])
    scripted = sum_wrenches(*(wrench_from_table(w) for w in wtabs))
    pulses = tuple(
        WrenchPulse(float(w["start"]), float(w["duration"]), w.get("force_world", (0.0, 0.0, 0.0)),
                    w.get("torque_body", (0.0, 0.0, 0.0)))
        for w in wtabs if w.get("kind") == "pulse"
    )
    if kind == "impulse" and not pulses:
        raise ParameterError(f"{source}: kind 'impulse' needs a [[wrench]] of kind 'pulse'")

    substeps = data.get("physics_substeps", 1)
    if not isinstance(substeps, int) or substeps < 1:
        raise ParameterError(f"{source}: physics_substeps must be an integer >= 1, got {substeps!r}")
    return Scenario(
        name=str(data.get("name", Path(source).stem)),
        title=str(data.get("title", "")),
        kind=kind,
        duration=_number("duration", data.get("duration", 10.0), positive=True),
        control_dt=_number("control_dt", data.get("control_dt", 1e-3), positive=True),
        physics_substeps=substeps,
        continuous=bool(data.get("continuous", False)),
        known_wrench=bool(data.get("known_wrench", True)),
        vehicle=vehicle,
        body=body,
        initial=initial,
        cases=tuple(cases),
        contact=contact,
        scripted=scripted,
        pulses=pulses,
        source=source,
        notes=str(data.get("notes", "")),
    )


def load_scenario(scenario: str | Path | Mapping[str, Any] | Scenario) -> Scenario:
    """A :class:`Scenario` from a name (``fig3`` ...), a TOML path, a parsed dict, or a Scenario (returned).

    Raises
    ------
    ParameterError
        If the file is missing or invalid (the message names the key and the rule).
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, Mapping):
        return _parse(scenario, str(scenario.get("name", "<dict>")), SCENARIO_DIR)
    p = Path(scenario)
    if str(scenario) in SCENARIO_NAMES or (p.suffix == "" and not p.exists()):
        p = SCENARIO_DIR / f"{scenario}.toml"
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(
            f"scenario {str(scenario)!r} not found (looked for {p}); known: {', '.join(SCENARIO_NAMES)}"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"scenario file {p} is not valid TOML: {exc}") from None
    return _parse(data, str(p), p.parent)


# ---------------------------------------------------------------------------------------------- results
@dataclass
class CaseResult:
    """One simulated case: its parameters, metrics and time series.

    Attributes
    ----------
    label : str
    params : dict
        Desired physics and inputs (JSON-ready).
    metrics : dict
        Per figure kind (see :func:`run_case`); lengths [m], times [s], angles [rad], forces [N].
    series : ClosedLoopResult
        The closed-loop time series.
    contact : dict of arrays or None
        For contact scenarios: ``tip_x``, ``tip_z``, ``surface_z`` [m] (world NED), ``penetration`` [m],
        ``in_contact`` (bool), ``force_x``, ``force_z`` [N] (contact force on the tip, world NED).
    wall_time : float
        Wall-clock time [s] of the simulation and metrics.
    """

    label: str
    params: dict[str, Any]
    metrics: dict[str, Any]
    series: ClosedLoopResult
    contact: dict[str, np.ndarray] | None = None
    wall_time: float = 0.0
    notes: list[str] = field(default_factory=list)


def _contact_series(scn: Scenario, res: ClosedLoopResult) -> dict[str, np.ndarray]:
    """Tool-tip kinematics and contact force, vectorised over the samples (same law as ToolContact)."""
    assert scn.contact is not None
    p = scn.contact.params
    d = np.array(p.tool_offset)
    w, x, y, z = res.quaternion.T
    R = np.empty((len(w), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    tip = res.position + R @ d
    tip_v = res.velocity + np.einsum("nij,nj->ni", R, np.cross(res.rates, d))
    ceiling = scn.contact.ceiling
    if isinstance(ceiling, FlatCeiling):
        surf = np.full(len(w), ceiling.height)
    else:
        surf = np.fromiter((ceiling(float(v)) for v in tip[:, 0]), float, len(w))
    inside = tip[:, 2] <= surf
    pen = np.where(inside, surf - tip[:, 2], 0.0)
    vx = tip_v[:, 0] if p.friction_velocity == "tip" else res.velocity[:, 0]
    return {
        "tip_x": tip[:, 0],
        "tip_z": tip[:, 2],
        "surface_z": surf,
        "penetration": pen,
        "in_contact": inside,
        "force_x": np.where(inside, -p.friction * vx, 0.0),
        "force_z": p.stiffness * pen,
    }


def _opt(v: float | None, nd: int = 6) -> float | None:
    return None if v is None else round(float(v), nd)


def _fall_metrics(scn: Scenario, case: Case, res: ClosedLoopResult) -> dict[str, Any]:
    md, kt = case.desired.mass, case.desired.damping_thrust
    drag_z = scn.body.drag[2]
    # Level free fall of the target dynamics with the plant's drag scaled by m_d/m: m_d v̇ = m_d g − (k̄_T + m_d/m c) v
    predicted = md * scn.vehicle.gravity / (kt + md / scn.vehicle.mass * drag_z)
    return {
        "terminal_speed": _opt(res.velocity[-1, 2]),
        "terminal_speed_predicted": _opt(predicted),
        "steady_thrust": _opt(res.thrust[-1]),
        "fall_distance": _opt(res.position[-1, 2] - res.position[0, 2]),
        "thrust_at_0.08s": _opt(np.interp(0.08, res.t - res.t[0], res.thrust)),
        # z = 0, w_e = 0: H_d must not rise (Prop. 2); under the 1 kHz zero-order hold this is the departure [J].
        "max_Hd_increase_per_step": float(np.max(np.diff(res.hamiltonian))),
    }


def _impulse_metrics(scn: Scenario, case: Case, res: ClosedLoopResult) -> dict[str, Any]:
    t0 = scn.pulses[0].start
    t = res.t
    roll = res.euler[:, 0]
    i_peak = int(np.argmax(np.abs(roll)))
    peak = abs(float(roll[i_peak]))
    band = 0.02 * peak
    outside = np.nonzero(np.abs(roll) > band)[0]
    settled = bool(len(outside) == 0 or outside[-1] < len(t) - 1)
    settling = float(t[outside[-1] + 1] - t0) if (len(outside) and settled) else None
    return {
        "peak_roll": _opt(peak),
        "time_of_peak": _opt(t[i_peak] - t0),
        "settling_time_2pct": _opt(settling),
        "peak_roll_torque": _opt(np.max(np.abs(res.torque[:, 0]))),
        "final_roll": _opt(roll[-1]),
        "max_pitch_yaw": _opt(np.max(np.abs(res.euler[:, 1:]))),
    }


def _contact_metrics(scn: Scenario, case: Case, res: ClosedLoopResult, c: dict[str, np.ndarray]) -> dict[str, Any]:
    t = res.t
    inside = c["in_contact"]
    dt = np.diff(t, append=t[-1])
    first = int(np.argmax(inside)) if inside.any() else None
    out: dict[str, Any] = {
        "max_penetration": _opt(c["penetration"].max(), 7),
        "final_penetration": _opt(c["penetration"][-1], 7),
        "time_to_first_contact": None if first is None else _opt(t[first] - t[0]),
        "time_out_of_contact_after_first": None,
        "contact_losses": None,
        "time_to_established_contact": None,
        "max_gap_after_first_contact": None,
        "final_pitch": _opt(res.euler[-1, 1]),
        "final_speed_x": _opt(res.velocity[-1, 0]),
        "final_contact_force_z": _opt(c["force_z"][-1]),
        "distance_x": _opt(res.position[-1, 0] - res.position[0, 0]),
    }
    if first is not None:
        after = inside[first:]
        # dt[k] = t[k+1] - t[k] is the interval that starts at sample k (0 for the last sample).
        out["time_out_of_contact_after_first"] = _opt(float(np.sum(dt[first:][~after])))
        losses = int(np.sum(after[:-1] & ~after[1:]))
        out["contact_losses"] = losses
        if inside[-1]:
            lost = np.nonzero(~inside)[0]
            last_out = lost[-1] if len(lost) else -1
            out["time_to_established_contact"] = _opt(t[last_out + 1] - t[0])
        gap = c["tip_z"][first:] - c["surface_z"][first:]
        out["max_gap_after_first_contact"] = _opt(max(0.0, float(gap.max())), 7)
    return out


def _mat_json(m: Sequence[Sequence[float]]) -> list[float] | list[list[float]]:
    """A diagonal matrix as its diagonal, any other as rows."""
    if all(m[i][j] == 0.0 for i in range(3) for j in range(3) if i != j):
        return [m[0][0], m[1][1], m[2][2]]
    return [list(r) for r in m]


def _case_params(scn: Scenario, case: Case) -> dict[str, Any]:
    des = case.desired
    margin = float(np.linalg.eigvalsh(np.array(des.damping_rot) - scn.vehicle.k_d * np.array(des.inertia)).min())
    return {
        "desired_mass": des.mass,
        "desired_inertia_N": _mat_json(des.inertia),
        "stiffness_KP": _mat_json(des.stiffness),
        "damping_thrust_kT_bar": des.damping_thrust,
        "damping_rot_KR_bar": _mat_json(des.damping_rot),
        "attitude_eta_star": list(des.attitude),
        "z": list(case.z),
        "KR_bar_minus_kd_N_min_eig": round(margin, 9),
        "known_wrench": scn.known_wrench,
    }


def _with_overrides(
    scn: Scenario,
    case: Case,
    desired_mass: float | None,
    desired_inertia: Sequence[float] | float | None,
) -> Case:
    if desired_mass is None and desired_inertia is None:
        return case
    kw: dict[str, Any] = {}
    if desired_mass is not None:
        kw["mass"] = desired_mass
    if desired_inertia is not None:
        kw["inertia"] = as_matrix3("desired inertia N", desired_inertia)
    des = replace(case.desired, **kw)
    check_compatible(scn.vehicle, des)
    parts = []
    if desired_mass is not None:
        parts.append(f"m_d = {des.mass:g} kg")
    if desired_inertia is not None:
        parts.append("N = diag(" + ", ".join(f"{des.inertia[i][i]:g}" for i in range(3)) + ")")
    return Case(", ".join(parts), des, case.z)


def run_case(
    scenario: str | Path | Mapping[str, Any] | Scenario,
    case_index: int = 0,
    *,
    desired_mass: float | None = None,
    desired_inertia: Sequence[float] | float | None = None,
    duration: float | None = None,
) -> CaseResult:
    """Simulate one case of a scenario and compute its metrics (the bench calls ``run_case("fig6", 0)``).

    Parameters
    ----------
    scenario : name, path, dict or Scenario
        ``"fig3"``, ``"fig4"``, ``"fig6"``, ``"fig7"``, a TOML path, a parsed TOML dict or a :class:`Scenario`.
    case_index : int
        Which ``[[case]]`` (0-based).
    desired_mass : float, optional
        Replace m_d [kg].
    desired_inertia : 1, 3 or 9 numbers, optional
        Replace N [kg m²] (3 numbers: a diagonal).
    duration : float, optional
        Replace the simulated time [s].

    Returns
    -------
    CaseResult
        Metrics by kind — fall: ``terminal_speed`` [m/s, down], ``steady_thrust`` [N]; impulse: ``peak_roll``
        [rad], ``settling_time_2pct`` [s from the start of the pulse]; contact: ``max_penetration``,
        ``final_penetration`` [m], ``time_to_first_contact`` [s], ``time_out_of_contact_after_first`` [s],
        ``final_pitch`` [rad], and more.

    Raises
    ------
    ParameterError
        For an unknown scenario, a bad index or parameters the controller refuses.
    """
    t_start = time.perf_counter()
    scn = load_scenario(scenario)
    if not (isinstance(case_index, int) and 0 <= case_index < len(scn.cases)):
        raise ParameterError(f"scenario {scn.name}: case index {case_index!r} not in 0..{len(scn.cases) - 1}")
    case = _with_overrides(scn, scn.cases[case_index], desired_mass, desired_inertia)
    dur = scn.duration if duration is None else _number("duration", duration, positive=True)
    ctrl = IdaPbcController(scn.vehicle, case.desired)
    body = RigidBody(scn.body, scn.initial)
    res = simulate(
        body, ctrl, dur,
        control_dt=scn.control_dt,
        physics_substeps=scn.physics_substeps,
        wrench=scn.wrench(),
        known_wrench=scn.known_wrench,
        z=case.z,
        continuous=scn.continuous,
    )
    contact = None
    if scn.kind == "fall":
        metrics = _fall_metrics(scn, case, res)
    elif scn.kind == "impulse":
        metrics = _impulse_metrics(scn, case, res)
    else:
        contact = _contact_series(scn, res)
        metrics = _contact_metrics(scn, case, res, contact)
    metrics["pitch_guard_hit"] = bool(res.in_guard.any())
    return CaseResult(case.label, _case_params(scn, case), metrics, res, contact, time.perf_counter() - t_start)


def run_scenario(
    scenario: str | Path | Mapping[str, Any] | Scenario,
    *,
    desired_mass: float | None = None,
    desired_inertia: Sequence[float] | float | None = None,
    duration: float | None = None,
) -> list[CaseResult]:
    """All cases of a scenario, or one (the first, modified) if ``desired_mass``/``desired_inertia`` is given."""
    scn = load_scenario(scenario)
    if desired_mass is not None or desired_inertia is not None:
        return [run_case(scn, 0, desired_mass=desired_mass, desired_inertia=desired_inertia, duration=duration)]
    return [run_case(scn, i, duration=duration) for i in range(len(scn.cases))]


# ---------------------------------------------------------------------------------------------- CLI
class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="offboard scenario",
        description="Run one of the paper's experiments (Yuksel et al. 2014, Sec. V) in the simulator.",
    )
    p.add_argument("name", help=f"scenario: {', '.join(SCENARIO_NAMES)} or the path of a scenario TOML file")
    p.add_argument("--out", default="out/scenarios", help="directory for the figure (default: out/scenarios)")
    p.add_argument("--json", action="store_true", help="print the parameters and metrics of each case as JSON")
    p.add_argument("--no-plot", action="store_true", help="do not write the figure")
    p.add_argument("--desired-mass", type=float, metavar="M", help="run one case with desired mass m_d = M [kg]")
    p.add_argument("--desired-inertia", metavar="a,b,c",
                   help="run one case with desired inertia N = diag(a, b, c) [kg m^2] (or 1 or 9 numbers)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time [s] (default: the file's)")
    return p


def _parse_inertia(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise _ArgError(f"--desired-inertia must be numbers separated by commas, got {text!r}") from None
    if len(vals) not in (1, 3, 9):
        raise _ArgError(f"--desired-inertia takes 1, 3 (diagonal) or 9 numbers, got {len(vals)}")
    return vals


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard scenario`` entry point; returns the exit code (2 for bad arguments or parameters)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        ns = parser.parse_args(argv)
        inertia = _parse_inertia(ns.desired_inertia) if ns.desired_inertia is not None else None
        if ns.desired_mass is not None and not (math.isfinite(ns.desired_mass) and ns.desired_mass > 0):
            raise _ArgError(f"--desired-mass must be > 0 [kg], got {ns.desired_mass}")
        if ns.duration is not None and not (math.isfinite(ns.duration) and 0 < ns.duration <= 600):
            raise _ArgError(f"--duration must be in (0, 600] s, got {ns.duration}")
        scn = load_scenario(ns.name)
        inertia_arg = inertia[0] if inertia is not None and len(inertia) == 1 else inertia
        results = run_scenario(scn, desired_mass=ns.desired_mass, desired_inertia=inertia_arg,
                               duration=ns.duration)
    except _ArgError as exc:
        parser.print_usage(sys.stderr)
        print(f"offboard scenario: error: {exc}", file=sys.stderr)
        return 2
    except ParameterError as exc:
        print(f"offboard scenario: error: {exc}", file=sys.stderr)
        return 2

    figure: str | None = None
    plot_note = None
    if not ns.no_plot:
        try:
            plots = importlib.import_module("sim.plots")
        except ImportError as exc:  # matplotlib missing
            plot_note = f"no figure: matplotlib is not installed ({exc}); install the 'plot' extra"
            print(f"offboard scenario: {plot_note}", file=sys.stderr)
        else:
            out_dir = Path(ns.out)
            try:
                out_dir.mkdir(parents=True, exist_ok=True)
                figure = str(plots.plot_scenario(scn, results, out_dir / f"{scn.name}.png"))
            except OSError as exc:
                print(f"offboard scenario: error: cannot write the figure in {out_dir}: {exc}", file=sys.stderr)
                return 2
    if ns.json:
        doc = {
            "scenario": scn.name,
            "title": scn.title,
            "kind": scn.kind,
            "source": scn.source,
            "duration": round(float(results[0].series.t[-1] - results[0].series.t[0]), 9),
            "control_dt": scn.control_dt,
            "figure": figure,
            "cases": [{"label": r.label, "params": r.params, "metrics": r.metrics,
                       "wall_time": round(r.wall_time, 4)} for r in results],
        }
        if plot_note:
            doc["note"] = plot_note
        print(json.dumps(doc, indent=2))
    else:
        for r in results:
            print(f"{scn.name} [{r.label}]: " + ", ".join(f"{k}={v}" for k, v in r.metrics.items()))
        if figure:
            print(f"figure: {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
