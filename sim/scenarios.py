"""The paper's experiments (Sec. V, Figs. 3, 4, 6, 7) as scenario files, a runner, metrics and a CLI.

Usage (``offboard scenario ...`` dispatches here)::

    offboard scenario NAME [--out DIR] [--json] [--no-plot] [--desired-mass M] [--desired-inertia a,b,c]
                           [--duration S]

``NAME`` is ``fig3``, ``fig4``, ``fig6``, ``fig7`` (files in ``config/scenarios/``) or the path of a scenario
TOML file. Writes ``DIR/NAME.png`` laid out like the paper's figure and, with ``--json``, prints per case its
parameters, metrics (defined in :data:`METRIC_DOCS`, printed with them) and notes, and the scenario file's
``notes``. ``--desired-mass`` / ``--desired-inertia`` run one case (the first of the file with these values
substituted). Bad arguments or parameters, and a run that diverges, print a message that says what to change
and return exit code 2. Warnings (e.g. a thrust beyond what the vehicle's rotors give: the scenarios' actuator
is ideal, as the paper's) go to stderr.

Scenario file (TOML; every key is checked, a misspelt key or a value of the wrong TOML type is an error that
names the file, the key and the expected type)::

    name, title, notes (strings), kind = "fall" | "impulse" | "contact", duration [s] (at least control_dt),
    control_dt [s], physics_substeps (integer), continuous (boolean), known_wrench (boolean: the controller is
    told the external wrench, as in the paper)
    [vehicle]   file (vehicle TOML, relative to the scenario file), and overrides mass [kg], drag [N s/m],
                gravity [m/s^2], k_d [1/s]
    [initial]   position [m], velocity [m/s] (world NED), euler [rad] (ZYX), rates [rad/s] (body FRD)
    [desired]   mass, inertia, stiffness, damping_thrust, damping_rot, attitude (see DesiredPhysics), z
    [[case]]    label, known_wrench (overrides the file's) and any [desired] key overriding it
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

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.physics.idapbc import ControllerInputError, IdaPbcController
from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams, as_matrix3, check_compatible
from sim import tomlcheck
from sim.closed_loop import ClosedLoopDivergedError, ClosedLoopFailsafeError, ClosedLoopResult, simulate
from sim.contact import ContactParams, FlatCeiling, RoughCeiling, ToolContact
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams, WrenchFunction
from sim.wrenches import WrenchPulse, sum_wrenches, wrench_from_table

__all__ = [
    "MAX_DURATION",
    "METRIC_DOCS",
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

SCENARIO_DIR = config_dir() / "scenarios"
SCENARIO_NAMES = ("fig3", "fig4", "fig6", "fig7")
KINDS = ("fall", "impulse", "contact")
MAX_DURATION = 600.0
"""Longest simulated time [s] a scenario may ask for (a file's ``duration`` or ``--duration``)."""

_TOP_KEYS = {"name", "title", "kind", "duration", "control_dt", "physics_substeps", "continuous", "known_wrench",
             "vehicle", "initial", "desired", "case", "contact", "wrench", "notes"}
_VEHICLE_KEYS = {"file", "mass", "drag", "gravity", "k_d"}
_INITIAL_KEYS = {"position", "velocity", "euler", "rates"}
_DESIRED_KEYS = {"mass", "inertia", "stiffness", "damping_thrust", "damping_rot", "attitude", "z"}
_CASE_KEYS = _DESIRED_KEYS | {"label", "known_wrench"}
_CONTACT_KEYS = {"tool_offset", "stiffness", "friction", "friction_velocity", "ceiling"}
_CEILING_KEYS = {
    "flat": {"kind", "height"},
    "rough": {"kind", "height", "bulge_x", "dent_x", "amplitude", "half_width"},
}


def _duration(where: str, key: str, v: Any, control_dt: float) -> float:
    """A simulated time [s]: a number in [control_dt, MAX_DURATION]."""
    d = tomlcheck.number(where, key, v, positive=True, unit="s")
    if d < control_dt:
        raise ParameterError(
            f"{where}: {key} = {d:g} s is shorter than one control period (control_dt = {control_dt:g} s): "
            "nothing would be simulated; give at least one control period"
        )
    if d > MAX_DURATION:
        raise ParameterError(f"{where}: {key} = {d:g} s is longer than the {MAX_DURATION:g} s a scenario may run")
    return d


@dataclass(frozen=True)
class Case:
    """One curve of a figure: a desired body, the high-level input z, whether the controller knows the wrench.

    Attributes
    ----------
    label : str
    desired : DesiredPhysics
    z : 4 floats
        z = (z_ρ [N], z_τ [rad/s²] × 3).
    known_wrench : bool
        The controller is told the plant's external wrench (a perfect sensor, as in the paper); False: it is
        told zero.
    """

    label: str
    desired: DesiredPhysics
    z: tuple[float, float, float, float]
    known_wrench: bool = True


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario file (see the module docstring for the format).

    ``thrust_limit`` [N] is what the vehicle file's rotors can give (number of rotors × ``max_thrust``); the
    scenarios' actuator is ideal and does not enforce it, the metrics report it.
    """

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
    thrust_limit: float = math.inf
    rotor_max_thrust: float = math.inf
    vehicle_file: str = ""

    def wrench(self) -> WrenchFunction | None:
        """The plant's external wrench: contact plus scripted wrenches (drag is in :attr:`body`)."""
        return sum_wrenches(self.contact, self.scripted)


def _desired(where: str, d: Mapping[str, Any]) -> tuple[DesiredPhysics, tuple[float, float, float, float]]:
    missing = {"mass", "inertia", "stiffness", "damping_thrust", "damping_rot"} - set(d)
    if missing:
        raise ParameterError(f"{where}: missing desired-physics key(s) {sorted(missing)} (give them in [desired])")
    chk = tomlcheck
    try:
        des = DesiredPhysics(
            mass=chk.number(where, "mass", d["mass"], positive=True, unit="kg"),
            inertia=chk.matrix3(where, "inertia", d["inertia"], unit="kg m^2"),
            stiffness=chk.matrix3(where, "stiffness", d["stiffness"], unit="N m/rad"),
            damping_thrust=chk.number(where, "damping_thrust", d["damping_thrust"], positive=True, unit="N s/m"),
            damping_rot=chk.matrix3(where, "damping_rot", d["damping_rot"], unit="N m s/rad"),
            attitude=chk.vector(where, "attitude", d.get("attitude", [0.0, 0.0, 0.0]), unit="rad"),
        )
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    z = chk.vector(where, "z", d.get("z", [0.0, 0.0, 0.0, 0.0]), 4, unit="z_rho N, z_tau rad/s^2 x 3")
    return des, z  # type: ignore[return-value]


def _ceiling(where: str, table: Mapping[str, Any]) -> FlatCeiling | RoughCeiling:
    tomlcheck.table(where, "[contact.ceiling]", table)
    kind = tomlcheck.string(where, "kind", table.get("kind", "flat"), choices=tuple(_CEILING_KEYS))
    tomlcheck.table(where, "[contact.ceiling]", table, _CEILING_KEYS[kind])
    args = {k: tomlcheck.number(where, k, v, unit="m") for k, v in table.items() if k != "kind"}
    try:
        return FlatCeiling(**args) if kind == "flat" else RoughCeiling(**args)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def _parse(data: Mapping[str, Any], source: str, base_dir: Path) -> Scenario:
    chk = tomlcheck
    chk.table(source, "the scenario", data, _TOP_KEYS)
    kind = chk.string(source, "kind", data.get("kind"), choices=KINDS)
    name = chk.string(source, "name", data.get("name", Path(source).stem))
    title = chk.string(source, "title", data.get("title", ""))
    notes = chk.string(source, "notes", data.get("notes", ""))
    control_dt = chk.number(source, "control_dt", data.get("control_dt", 1e-3), positive=True, unit="s")
    duration = _duration(source, "duration", data.get("duration", 10.0), control_dt)
    substeps = chk.integer(source, "physics_substeps", data.get("physics_substeps", 1), minimum=1)
    continuous = chk.boolean(source, "continuous", data.get("continuous", False))
    known_wrench = chk.boolean(source, "known_wrench", data.get("known_wrench", True))

    where = f"{source} [vehicle]"
    veh = chk.table(source, "[vehicle]", data.get("vehicle", {}), _VEHICLE_KEYS)
    vfile = base_dir / chk.string(where, "file", veh.get("file", "../vehicles/quad_x.toml"))
    af = load_airframe(vfile)
    mass = chk.number(where, "mass", veh.get("mass", af.mass), positive=True, unit="kg")
    gravity = chk.number(where, "gravity", veh.get("gravity", af.gravity), positive=True, unit="m/s^2")
    k_d = chk.number(where, "k_d", veh.get("k_d", af.k_d), positive=True, unit="1/s")
    drag = chk.vector(where, "drag", veh.get("drag", list(af.drag)), unit="N s/m, per world axis")
    try:
        vehicle = VehicleParams(mass, af.inertia, k_d, gravity)
        body = RigidBodyParams(mass, af.inertia, drag, gravity)  # type: ignore[arg-type]
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None

    where = f"{source} [initial]"
    ini = chk.table(source, "[initial]", data.get("initial", {}), _INITIAL_KEYS)
    units = {"position": "m, world NED", "velocity": "m/s, world NED", "euler": "rad, ZYX", "rates": "rad/s, body FRD"}
    iv = {k: chk.vector(where, k, ini.get(k, [0.0, 0.0, 0.0]), unit=u) for k, u in units.items()}
    try:
        initial = BodyState.from_euler(iv["position"], iv["velocity"], iv["euler"], iv["rates"])
    except ValueError as exc:
        raise ParameterError(f"{where}: {exc}") from None

    shared = chk.table(source, "[desired]", data.get("desired", {}), _DESIRED_KEYS)
    case_tables = chk.array_of_tables(source, "case", data.get("case", []))
    if not case_tables:
        raise ParameterError(f"{source}: needs at least one [[case]]")
    cases = []
    for i, ct in enumerate(case_tables):
        where = f"{source} [[case]] #{i + 1}"
        chk.table(where, "the case", ct, _CASE_KEYS)
        merged = {**shared, **{k: v for k, v in ct.items() if k not in ("label", "known_wrench")}}
        des, z = _desired(where, merged)
        try:
            check_compatible(vehicle, des)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        label = chk.string(where, "label", ct.get("label", f"case {i + 1}"))
        cases.append(Case(label, des, z, chk.boolean(where, "known_wrench", ct.get("known_wrench", known_wrench))))

    contact = None
    if "contact" in data:
        where = f"{source} [contact]"
        ctab = chk.table(source, "[contact]", data["contact"], _CONTACT_KEYS)
        try:
            params = ContactParams(
                tool_offset=chk.vector(where, "tool_offset", ctab.get("tool_offset", [0.2, 0.0, -0.2]),
                                       unit="m, body FRD"),  # type: ignore[arg-type]
                stiffness=chk.number(where, "stiffness", ctab.get("stiffness", 2000.0), positive=True, unit="N/m"),
                friction=chk.number(where, "friction", ctab.get("friction", 0.1), nonneg=True, unit="N s/m"),
                friction_velocity=chk.string(where, "friction_velocity", ctab.get("friction_velocity", "tip"),
                                             choices=("tip", "cog")),
            )
        except ParameterError as exc:
            msg = str(exc)
            raise ParameterError(msg if msg.startswith(where) else f"{where}: {msg}") from None
        contact = ToolContact(params, _ceiling(f"{source} [contact.ceiling]", ctab.get("ceiling", {})))
    elif kind == "contact":
        raise ParameterError(f"{source}: kind 'contact' needs a [contact] table")

    built = [wrench_from_table(w, f"{source} [[wrench]] #{i + 1}")
             for i, w in enumerate(chk.array_of_tables(source, "wrench", data.get("wrench", [])))]
    pulses = tuple(w for w in built if isinstance(w, WrenchPulse))
    if kind == "impulse" and not pulses:
        raise ParameterError(f"{source}: kind 'impulse' needs a [[wrench]] of kind 'pulse'")

    n_rotors = len(af.rotor_positions)
    return Scenario(
        name=name,
        title=title,
        kind=kind,
        duration=duration,
        control_dt=control_dt,
        physics_substeps=substeps,
        continuous=continuous,
        known_wrench=known_wrench,
        vehicle=vehicle,
        body=body,
        initial=initial,
        cases=tuple(cases),
        contact=contact,
        scripted=sum_wrenches(*built),
        pulses=pulses,
        source=source,
        notes=notes.strip(),
        thrust_limit=n_rotors * af.max_thrust,
        rotor_max_thrust=af.max_thrust,
        vehicle_file=str(vfile),
    )


def load_scenario(scenario: str | Path | Mapping[str, Any] | Scenario) -> Scenario:
    """A :class:`Scenario` from a name (``fig3`` ...), a TOML path, a parsed dict, or a Scenario (returned).

    Raises
    ------
    ParameterError
        If the file is missing, unreadable or invalid (the message names the file, the key and the rule).
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, Mapping):
        name = scenario.get("name", "<dict>")
        return _parse(scenario, name if isinstance(name, str) else "<dict>", SCENARIO_DIR)
    p = Path(scenario)
    if str(scenario) in SCENARIO_NAMES or (p.suffix == "" and not p.exists()):
        p = SCENARIO_DIR / f"{scenario}.toml"
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(
            f"scenario {str(scenario)!r} not found (looked for {p}); known: {', '.join(SCENARIO_NAMES)} "
            "or the path of a scenario TOML file"
        ) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"scenario file {p} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"cannot read the scenario file {p}: {exc.strerror or exc}") from None
    return _parse(data, str(p), p.parent)


# ---------------------------------------------------------------------------------------------- results
METRIC_DOCS: dict[str, str] = {
    # every kind
    "peak_thrust": "largest commanded thrust rho over the run [N]",
    "min_thrust": "smallest commanded thrust rho over the run [N] (rotors cannot push: < 0 is not flyable)",
    "thrust_limit": "what the vehicle file's rotors give: number of rotors x max_thrust [N]; the scenarios' "
                    "actuator is ideal (as the paper's) and does not enforce it",
    "thrust_limit_exceeded": "peak_thrust > thrust_limit (a warning is printed)",
    "pitch_guard_hit": "the controller's Remark-2 guard band near theta = +-pi/2 was entered (continuous mode only: "
                       "sampled, the control cycle fails safe there and the run stops with an error)",
    # fall
    "terminal_speed": "final down speed of the CoG [m/s] (NED +z)",
    "terminal_speed_predicted": "m_d g / (k_T_bar + m_d/m k_drag,z) [m/s], the level fall of (41) with the "
                                "plant's drag",
    "steady_thrust": "final commanded thrust [N]",
    "fall_distance": "z(end) - z(0) [m] (NED: positive is down)",
    "thrust_at_0.08s": "thrust 0.08 s after the start [N] (the paper's inset)",
    "max_Hd_increase_per_step": "largest change of H_d over one control step [J]; < 0: it never rose",
    # impulse
    "peak_roll": "largest |phi| [rad]",
    "time_of_peak": "time of the largest |phi| after the start of the pulse [s]",
    "settling_time_2pct": "time after the start of the pulse from which |phi| stays within 2 % of peak_roll [s]",
    "peak_roll_torque_body": "largest |tau_bar_x| [N m], the body torque applied by the controller (FRD); "
                             "about -tau_e for every N because J << N",
    "peak_roll_tau_generalised": "largest |tau_x| [rad/s^2], the generalised input of (40) before the "
                                 "precompensation (8); it carries the (N^-1 - I) tau_e term, so it grows as N "
                                 "shrinks",
    "final_roll": "phi at the end [rad]",
    "max_pitch_yaw": "largest |theta|, |psi| [rad]",
    # contact
    "max_penetration": "largest penetration max(0, p_z - t_z) of the tool tip into the ceiling [m]",
    "final_penetration": "penetration at the end [m]",
    "time_of_max_penetration": "time of max_penetration [s]: how long the tip takes to load the contact",
    "time_to_first_contact": "first sample with the tip on or in the ceiling [s] (0: it starts on the plane)",
    "time_out_of_contact_after_first": "total time out of contact after the first contact [s]",
    "contact_losses": "number of times the tip left the ceiling after the first contact",
    "time_to_lasting_contact": "start of the final unbroken contact interval [s] (in contact from then to the "
                               "end; null if out of contact at the end)",
    "contact_settling_time": "time from which the tip stays in contact with |vertical tip speed| <= 1 mm/s to the "
                             "end [s]: the bounce has died out (null if never)",
    "max_gap_after_first_contact": "largest distance of the tip below the ceiling after the first contact [m]",
    "final_pitch": "theta at the end [rad]",
    "min_pitch": "smallest theta [rad]: the most nose-down tilt (theta* = -0.15 rad in the sliding tasks)",
    "final_speed_x": "CoG x speed at the end [m/s], world NED",
    "final_contact_force_z": "contact force k_wall * penetration at the end [N]",
    "distance_x": "x(end) - x(0) of the CoG [m]",
}
"""One-line definition, with unit, of every metric :func:`run_case` reports (printed with ``--json``)."""

_SETTLED_TIP_SPEED = 1e-3
"""|vertical tip speed| [m/s] below which the contact counts as settled (``contact_settling_time``)."""


@dataclass
class CaseResult:
    """One simulated case: its parameters, metrics and time series.

    Attributes
    ----------
    label : str
    params : dict
        Desired physics and inputs (JSON-ready).
    metrics : dict
        Per figure kind (see :data:`METRIC_DOCS`); lengths [m], times [s], angles [rad], forces [N].
    series : ClosedLoopResult
        The closed-loop time series.
    contact : dict of arrays or None
        For contact scenarios, :meth:`sim.contact.ToolContact.readings` of every sample: ``tip_x``, ``tip_z``
        [m] and ``tip_vx``, ``tip_vz`` [m/s] (world NED), ``surface_z``, ``gap``, ``penetration`` [m],
        ``in_contact`` (bool), ``force_x``, ``force_z`` [N] (contact force on the tip, world NED).
    wall_time : float
        Wall-clock time [s] of the simulation and metrics.
    notes : list of str
        Warnings about the case (thrust beyond the vehicle's rotors, negative thrust, the pitch guard entered);
        ``offboard scenario`` prints them on stderr and in the JSON.
    """

    label: str
    params: dict[str, Any]
    metrics: dict[str, Any]
    series: ClosedLoopResult
    contact: dict[str, np.ndarray] | None = None
    wall_time: float = 0.0
    notes: list[str] = field(default_factory=list)


def _opt(v: float | None, nd: int = 6) -> float | None:
    return None if v is None else round(float(v), nd)


def _last_violation_end(t: np.ndarray, bad: np.ndarray) -> float | None:
    """Time from which ``bad`` is False up to the end (t[0] if never bad; None if bad at the end)."""
    idx = np.nonzero(bad)[0]
    if len(idx) == 0:
        return float(t[0] - t[0])
    if idx[-1] == len(t) - 1:
        return None
    return float(t[idx[-1] + 1] - t[0])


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
    settled_from = _last_violation_end(t, np.abs(roll) > 0.02 * peak)
    return {
        "peak_roll": _opt(peak),
        "time_of_peak": _opt(t[i_peak] - t0),
        "settling_time_2pct": None if settled_from is None else _opt(settled_from + t[0] - t0),
        "peak_roll_torque_body": _opt(np.max(np.abs(res.torque[:, 0]))),
        "peak_roll_tau_generalised": _opt(np.max(np.abs(res.tau[:, 0]))),
        "final_roll": _opt(roll[-1]),
        "max_pitch_yaw": _opt(np.max(np.abs(res.euler[:, 1:]))),
    }


def _contact_metrics(scn: Scenario, case: Case, res: ClosedLoopResult, c: dict[str, np.ndarray]) -> dict[str, Any]:
    t = res.t
    inside = c["in_contact"]
    dt = np.diff(t, append=t[-1])
    first = int(np.argmax(inside)) if inside.any() else None
    i_max = int(np.argmax(c["penetration"]))
    out: dict[str, Any] = {
        "max_penetration": _opt(c["penetration"][i_max], 7),
        "final_penetration": _opt(c["penetration"][-1], 7),
        "time_of_max_penetration": _opt(t[i_max] - t[0]) if inside.any() else None,
        "time_to_first_contact": None if first is None else _opt(t[first] - t[0]),
        "time_out_of_contact_after_first": None,
        "contact_losses": None,
        "time_to_lasting_contact": None,
        "contact_settling_time": _opt(_last_violation_end(t, ~inside | (np.abs(c["tip_vz"]) > _SETTLED_TIP_SPEED))),
        "max_gap_after_first_contact": None,
        "final_pitch": _opt(res.euler[-1, 1]),
        "min_pitch": _opt(np.min(res.euler[:, 1])),
        "final_speed_x": _opt(res.velocity[-1, 0]),
        "final_contact_force_z": _opt(c["force_z"][-1]),
        "distance_x": _opt(res.position[-1, 0] - res.position[0, 0]),
    }
    if first is not None:
        after = inside[first:]
        # dt[k] = t[k+1] - t[k] is the interval that starts at sample k (0 for the last sample).
        out["time_out_of_contact_after_first"] = _opt(float(np.sum(dt[first:][~after])))
        out["contact_losses"] = int(np.sum(after[:-1] & ~after[1:]))
        out["time_to_lasting_contact"] = _opt(_last_violation_end(t, ~inside))
        gap = c["gap"][first:]
        out["max_gap_after_first_contact"] = _opt(max(0.0, float(gap.max())), 7)
    return out


def _thrust_metrics(scn: Scenario, res: ClosedLoopResult) -> dict[str, Any]:
    peak = float(np.max(res.thrust))
    return {
        "peak_thrust": _opt(peak),
        "min_thrust": _opt(np.min(res.thrust)),
        "thrust_limit": _opt(scn.thrust_limit),
        "thrust_limit_exceeded": bool(peak > scn.thrust_limit),
    }


def _case_notes(scn: Scenario, metrics: Mapping[str, Any]) -> list[str]:
    notes = []
    if metrics["thrust_limit_exceeded"]:
        n = round(scn.thrust_limit / scn.rotor_max_thrust)
        notes.append(
            f"peak thrust {metrics['peak_thrust']:.1f} N exceeds what the vehicle's rotors give, "
            f"{scn.thrust_limit:g} N ({n} x {scn.rotor_max_thrust:g} N in {Path(scn.vehicle_file).name}); "
            "the actuator here is ideal (as in the paper), so this run is not limited by it"
        )
    if metrics["min_thrust"] < 0.0:
        notes.append(f"the thrust goes negative (min {metrics['min_thrust']:.2f} N): rotors cannot produce that; "
                     "the actuator here is ideal (as in the paper)")
    if metrics["pitch_guard_hit"]:
        notes.append("the pitch entered the controller's guard band near +-pi/2 (Remark 2): the law was not "
                     "applied exactly there")
    return notes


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
        "known_wrench": case.known_wrench,
    }


def _fastest_rate(scn: Scenario, case: Case) -> tuple[float, str]:
    """The fastest rate [1/s] of the desired closed loop, and its name (for the divergence hint)."""
    des = case.desired
    N = np.array(des.inertia)
    rates = {
        "k_T_bar / m_d": des.damping_thrust / des.mass,
        "the largest eigenvalue of N^-1 K_R_bar": float(np.max(np.abs(np.linalg.eigvals(
            np.linalg.solve(N, np.array(des.damping_rot)))))),
    }
    if scn.contact is not None:
        rates["sqrt(k_wall / m_d)"] = math.sqrt(scn.contact.params.stiffness / des.mass)
    name = max(rates, key=rates.__getitem__)
    return rates[name], name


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
    try:
        if desired_inertia is not None:
            kw["inertia"] = as_matrix3("desired inertia N", desired_inertia)
        des = replace(case.desired, **kw)
        check_compatible(scn.vehicle, des)
    except ParameterError as exc:
        given = " and ".join(k for k, v in (("desired mass", desired_mass), ("desired inertia", desired_inertia))
                             if v is not None)
        raise ParameterError(f"scenario {scn.name} with the {given} given: {exc}") from None
    parts = []
    if desired_mass is not None:
        parts.append(f"m_d = {des.mass:g} kg")
    if desired_inertia is not None:
        parts.append("N = diag(" + ", ".join(f"{des.inertia[i][i]:g}" for i in range(3)) + ")")
    if not case.known_wrench:
        parts.append("wrench unknown")
    return Case(", ".join(parts), des, case.z, case.known_wrench)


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
        Replace the simulated time [s]; at least one control period, at most :data:`MAX_DURATION`.

    Returns
    -------
    CaseResult
        Metrics by kind (definitions and units in :data:`METRIC_DOCS`) — every kind: ``peak_thrust``,
        ``thrust_limit`` [N]; fall: ``terminal_speed`` [m/s, down], ``steady_thrust`` [N]; impulse:
        ``peak_roll`` [rad], ``settling_time_2pct`` [s from the start of the pulse], ``peak_roll_torque_body``
        [N m], ``peak_roll_tau_generalised`` [rad/s²]; contact: ``max_penetration``, ``final_penetration`` [m],
        ``time_to_first_contact``, ``time_to_lasting_contact``, ``contact_settling_time``,
        ``time_out_of_contact_after_first`` [s], ``final_pitch`` [rad], and more.

    Raises
    ------
    ParameterError
        For an unknown scenario, a bad index, duration or parameters the controller refuses.
    ClosedLoopDivergedError
        If the closed loop blows up (e.g. a desired body too fast for the control period); the message says
        when and what to change.
    """
    t_start = time.perf_counter()
    scn = load_scenario(scenario)
    if not (isinstance(case_index, int) and 0 <= case_index < len(scn.cases)):
        raise ParameterError(f"scenario {scn.name}: case index {case_index!r} not in 0..{len(scn.cases) - 1}")
    case = _with_overrides(scn, scn.cases[case_index], desired_mass, desired_inertia)
    dur = scn.duration if duration is None else _duration(f"scenario {scn.name}", "duration", duration,
                                                          scn.control_dt)
    ctrl = IdaPbcController(scn.vehicle, case.desired)
    body = RigidBody(scn.body, scn.initial)
    try:
        res = simulate(
            body, ctrl, dur,
            control_dt=scn.control_dt,
            physics_substeps=scn.physics_substeps,
            wrench=scn.wrench(),
            known_wrench=case.known_wrench,
            z=case.z,
            continuous=scn.continuous,
        )
    except ClosedLoopFailsafeError as exc:
        raise ClosedLoopFailsafeError(
            exc.t, exc.reason,
            f"scenario {scn.name} [{case.label}]: the control cycle failed safe at t = {exc.t:.4g} s: {exc.reason} "
            "(the app would stop commanding here; keep the attitude away from pitch +-pi/2)",
        ) from exc
    except ClosedLoopDivergedError as exc:
        rate, which = _fastest_rate(scn, case)
        raise ClosedLoopDivergedError(
            exc.t, exc.cause,
            f"scenario {scn.name} [{case.label}]: the closed loop diverged at t = {exc.t:.4g} s ({exc.cause}): "
            f"raise m_d / N or shorten control_dt (the fastest desired rate, {which}, is {rate:.4g} 1/s, so "
            f"rate x control_dt = {rate * scn.control_dt:.3g}; the zero-order hold needs it well below 1)",
        ) from exc.cause
    except ValueError as exc:
        raise ParameterError(f"scenario {scn.name} [{case.label}]: {exc}") from None
    contact = None
    if scn.kind == "fall":
        metrics = _fall_metrics(scn, case, res)
    elif scn.kind == "impulse":
        metrics = _impulse_metrics(scn, case, res)
    else:
        assert scn.contact is not None
        contact = scn.contact.readings(res.position, res.velocity, res.quaternion, res.rates)
        metrics = _contact_metrics(scn, case, res, contact)
    metrics.update(_thrust_metrics(scn, res))
    metrics["pitch_guard_hit"] = bool(res.in_guard.any())
    return CaseResult(case.label, _case_params(scn, case), metrics, res, contact, time.perf_counter() - t_start,
                      _case_notes(scn, metrics))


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
    p = _Parser(allow_abbrev=False,
        prog="offboard scenario",
        description="Run one of the paper's experiments (Yuksel et al. 2014, Sec. V) in the simulator.",
    )
    p.add_argument("name", help=f"scenario: {', '.join(SCENARIO_NAMES)} or the path of a scenario TOML file")
    p.add_argument("--out", default="out/scenarios", help="directory for the figure (default: out/scenarios)")
    p.add_argument("--json", action="store_true",
                   help="print the parameters, metrics (with their definitions) and notes of each case as JSON")
    p.add_argument("--no-plot", action="store_true", help="do not write the figure")
    p.add_argument("--desired-mass", type=float, metavar="M",
                   help="run one case with desired mass m_d = M [kg] (default: every case of the file)")
    p.add_argument("--desired-inertia", metavar="a,b,c",
                   help="run one case with desired inertia N [kg m^2]: 1, 3 (diagonal a,b,c) or 9 numbers (default: "
                   "every case of the file)")
    p.add_argument("--duration", type=float, metavar="S",
                   help=f"simulated time [s], from one control period to {MAX_DURATION:g} s (default: the file's)")
    return p


def _parse_inertia(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise _ArgError(f"--desired-inertia must be numbers separated by commas, e.g. 1,1,1; got {text!r}") from None
    if len(vals) not in (1, 3, 9):
        raise _ArgError(f"--desired-inertia takes 1, 3 (diagonal) or 9 numbers, got {len(vals)} in {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise _ArgError(f"--desired-inertia must be finite numbers [kg m^2], got {text!r}")
    return vals


def _error(message: str) -> int:
    print(f"offboard scenario: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard scenario`` entry point; returns the exit code (2 for bad arguments or parameters, or a run that
    diverged; the message says what to change)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        ns = parser.parse_args(argv)
        inertia = _parse_inertia(ns.desired_inertia) if ns.desired_inertia is not None else None
        if ns.desired_mass is not None and not (math.isfinite(ns.desired_mass) and ns.desired_mass > 0):
            raise _ArgError(f"--desired-mass must be a finite number > 0 [kg], got {ns.desired_mass}")
        if ns.duration is not None and not (math.isfinite(ns.duration) and 0 < ns.duration <= MAX_DURATION):
            raise _ArgError(f"--duration must be in (0, {MAX_DURATION:g}] s, got {ns.duration}")
    except _ArgError as exc:  # one line with a pointer to --help, as the other offboard commands (no usage first)
        return _error(f"{exc} (see offboard scenario --help)")
    try:
        scn = load_scenario(ns.name)
        if ns.duration is not None and ns.duration < scn.control_dt:
            raise ParameterError(f"--duration {ns.duration:g} s is shorter than one control period of {scn.name} "
                                 f"(control_dt = {scn.control_dt:g} s): nothing would be simulated")
        inertia_arg = inertia[0] if inertia is not None and len(inertia) == 1 else inertia
        results = run_scenario(scn, desired_mass=ns.desired_mass, desired_inertia=inertia_arg,
                               duration=ns.duration)
    except ParameterError as exc:
        return _error(str(exc))
    except ClosedLoopDivergedError as exc:
        return _error(str(exc))
    except (ControllerInputError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        return _error(f"the closed loop diverged ({exc}): raise m_d / N or shorten control_dt")

    for r in results:
        for note in r.notes:
            print(f"offboard scenario: warning: {scn.name} [{r.label}]: {note}", file=sys.stderr)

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
                return _error(f"cannot write the figure in {out_dir}: {exc}")
    if ns.json:
        used = {k for r in results for k in r.metrics}
        doc = {
            "scenario": scn.name,
            "title": scn.title,
            "kind": scn.kind,
            "source": scn.source,
            "notes": scn.notes,
            "duration": round(float(results[0].series.t[-1] - results[0].series.t[0]), 9),
            "control_dt": scn.control_dt,
            "figure": figure,
            "cases": [{"label": r.label, "params": r.params, "metrics": r.metrics, "notes": r.notes,
                       "wall_time": round(r.wall_time, 4)} for r in results],
            "metric_definitions": {k: v for k, v in METRIC_DOCS.items() if k in used},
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
