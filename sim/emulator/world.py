"""Emulator world files: the tool-tip ceiling (height relative to home), the tool, scripted wrenches (at the CoG,
or through the tool where the force/torque sensor measures them), the start pose and per-link faults, read from
TOML (see :func:`load_world`)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Quat, Vec3
from sim.contact import ContactParams, FlatCeiling, RoughCeiling
from sim.faults import FaultSpec, parse_fault_spec
from sim.rigid_body import WrenchFunction
from sim.wrenches import wrenches_from_tables

__all__ = ["ToolLoad", "World", "load_world"]


@dataclass(frozen=True)
class World:
    """Scenario world: ceiling (height relative to home, NED), tool, scripted wrenches, start, faults, boot."""

    ceiling: FlatCeiling | RoughCeiling | None = None
    contact: ContactParams = field(default_factory=ContactParams)
    wrench_tables: tuple[dict, ...] = ()
    tool_wrench_tables: tuple[dict, ...] = ()
    start_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw: float = 0.0
    faults: dict[str, FaultSpec] = field(default_factory=dict)


def load_world(path: str | Path | None) -> World:
    """Read a scenario/world TOML file (``None``: open sky, no tool contact).

    Keys::

        [ceiling]  height = -1.5 (m, NED, relative to home: negative is above), profile = "flat" | "rough",
                   bulge_x, dent_x, amplitude, half_width (rough), k_wall = 2000 (N/m), mu = 0.1 (N s/m),
                   friction_velocity = "tip"
        [tool]     offset = [0.2, 0.0, -0.2] (m, body FRD)
        [start]    position = [0, 0, 0] (m, NED), yaw = 0 (rad)
        [[wrench]] see sim.wrenches (pulse / sine / constant): applied at the CoG, not seen by the F/T sensor
        [[tool_wrench]] same keys, applied to the tool at its tip (force_world [N] world NED at the tip,
                   torque_body [N m] a couple in body FRD): the F/T sensor measures it
        [faults.api], [faults.gcs]  see sim.faults
    """
    if path is None:
        return World()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ParameterError(f"world file {p} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"world file {p} is not valid TOML: {exc}") from None
    known = {"ceiling", "tool", "start", "wrench", "tool_wrench", "faults", "name", "description"}
    unknown = set(data) - known
    if unknown:
        raise ParameterError(f"world file {p}: unknown section(s) {sorted(unknown)}; known: {sorted(known)}")
    tool = data.get("tool", {})
    c = data.get("ceiling")
    ceiling = None
    cp = ContactParams(tool_offset=tuple(tool.get("offset", (0.2, 0.0, -0.2))))
    if c is not None:
        profile = c.get("profile", "flat")
        h = float(c.get("height", -0.2))
        if profile == "flat":
            ceiling = FlatCeiling(h)
        elif profile == "rough":
            ceiling = RoughCeiling(h, float(c.get("bulge_x", 4.0)), float(c.get("dent_x", 9.0)),
                                   float(c.get("amplitude", 0.03)), float(c.get("half_width", 0.5)))
        else:
            raise ParameterError(f"world file {p}: ceiling profile must be 'flat' or 'rough', got {profile!r}")
        cp = ContactParams(cp.tool_offset, float(c.get("k_wall", 2000.0)), float(c.get("mu", 0.1)),
                           str(c.get("friction_velocity", "tip")))
    start = data.get("start", {})
    faults = {k: parse_fault_spec(v) for k, v in data.get("faults", {}).items()}
    for role in faults:
        if role not in ("api", "gcs"):
            raise ParameterError(f"world file {p}: faults for unknown link {role!r} (api or gcs)")
    wrench_tables = tuple(data.get("wrench", ()))
    tool_tables = tuple(data.get("tool_wrench", ()))
    wrenches_from_tables(wrench_tables)  # validate now
    wrenches_from_tables(tool_tables)
    return World(ceiling, cp, wrench_tables, tool_tables, tuple(start.get("position", (0.0, 0.0, 0.0))),
                 float(start.get("yaw", 0.0)), faults)


class ToolLoad:
    """Scripted wrenches applied to the tool at its tip, as a CoG wrench callable for the rigid body.

    ``scripted(t, ...) -> (f [N] world NED at the tip, c [N m] couple in body FRD)``; at the CoG (eq. 46) this is
    f_e = f and τ_e = c + d × (Rᵀ f). :meth:`at_tip` gives what the F/T sensor measures: (Rᵀ f, c), body FRD.
    """

    def __init__(self, scripted: WrenchFunction, tool_offset: Vec3) -> None:
        self.scripted = scripted
        self.d = tool_offset

    def at_tip(self, t: float, position: Vec3, velocity: Vec3, q: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        (f0, f1, f2), c = self.scripted(t, position, velocity, q, rates)
        w, x, y, z = q
        # Rᵀ f
        b0 = (1 - 2 * (y * y + z * z)) * f0 + 2 * (x * y + w * z) * f1 + 2 * (x * z - w * y) * f2
        b1 = 2 * (x * y - w * z) * f0 + (1 - 2 * (x * x + z * z)) * f1 + 2 * (y * z + w * x) * f2
        b2 = 2 * (x * z + w * y) * f0 + 2 * (y * z - w * x) * f1 + (1 - 2 * (x * x + y * y)) * f2
        return (b0, b1, b2), (c[0], c[1], c[2])

    def __call__(self, t: float, position: Vec3, velocity: Vec3, q: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        (f0, f1, f2), c = self.scripted(t, position, velocity, q, rates)
        (b0, b1, b2), _ = self.at_tip(t, position, velocity, q, rates)
        d0, d1, d2 = self.d
        return (f0, f1, f2), (c[0] + d1 * b2 - d2 * b1, c[1] + d2 * b0 - d0 * b2, c[2] + d0 * b1 - d1 * b0)
