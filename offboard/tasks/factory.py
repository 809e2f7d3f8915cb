"""Build a flight's outer loop and task from its validated configuration (shared by both backends).

:func:`position_loop` makes the position loop of the desired body in force; :func:`make_task` the task the
configuration names (``hover``, ``slide``, ``step``, ``identify``, ``verify``, ``land``) around it. The main backend
(:mod:`offboard.flight.supervisor`) flies exactly these, whatever the backend. :func:`ground_refusal` says when a
task has nothing to do where the vehicle is (``land`` on the ground), before anything is armed or commanded.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from offboard.tasks.hover import HoverTask
from offboard.tasks.land import LandTask
from offboard.tasks.position_loop import PositionLoop
from offboard.tasks.slide import SlideTask
from offboard.tasks.step import StepTask

if TYPE_CHECKING:
    from offboard.config.airframe import Airframe
    from offboard.config.fly import TaskConfig
    from offboard.physics.params import DesiredPhysics
    from offboard.tasks.identify import IdentifyTask
    from offboard.tasks.verify import VerifyTask

__all__ = ["attitude_frequency", "ground_refusal", "make_task", "position_loop"]


def position_loop(task: TaskConfig, airframe: Airframe, desired: DesiredPhysics, max_thrust: float,
                  max_tilt: float) -> PositionLoop:
    """The position loop of a flight.

    Parameters
    ----------
    task : TaskConfig
        Its gains; their tilt limit is lowered to ``max_tilt`` when larger, and the horizontal gains are slowed
        for a slow desired attitude (:meth:`PositionGains.for_attitude` with :func:`attitude_frequency`).
    airframe : Airframe
        Mass [kg] and gravity [m/s²] of the vehicle.
    desired : DesiredPhysics
        The desired body in force: the loop's feed-forward is m k̄_T / m_d [N s/m], the desired thrust-axis
        damping, which it cancels on the reference velocity.
    max_thrust : float
        Collective thrust limit [N].
    max_tilt : float
        Tilt limit [rad] of the flight (``--max-tilt``).
    """
    gains = task.gains if task.gains.max_tilt <= max_tilt else \
        type(task.gains)(**{**task.gains.__dict__, "max_tilt": max_tilt})
    gains, _ = gains.for_attitude(attitude_frequency(desired))
    ff = airframe.mass * desired.damping_thrust / desired.mass
    return PositionLoop(airframe.mass, airframe.gravity, ff, max_thrust, gains)


def attitude_frequency(desired: DesiredPhysics) -> float:
    """ω_att [rad/s]: the slower of the desired body's roll and pitch natural frequencies √(K_P,ii / N_ii)
    (N η̈ + K̄_R η̇ + K_P (η − η*) = τ_e), which the horizontal position loop runs on."""
    return min(math.sqrt(desired.stiffness[i][i] / desired.inertia[i][i]) for i in (0, 1))


def ground_refusal(kind: str, on_ground: bool) -> str | None:
    """Why task ``kind`` has nothing to do on a vehicle that is on the ground (``on_ground``), or None.

    Only ``land`` starts from the air; every other task takes off first. The supervisor refuses before arming
    (exit code 2), so a landed vehicle is never armed and put in the offboard mode only to be reported landed."""
    if kind == "land" and on_ground:
        return ("--task land: the vehicle is already on the ground (landed, or disarmed), so there is "
                "nothing to land; nothing was armed or commanded. Fly --task hover first, or land from the air")
    return None


def make_task(task: TaskConfig, airframe: Airframe, loop: PositionLoop, home_z: float, yaw_limit: float | None = None,
              ) -> HoverTask | SlideTask | LandTask | StepTask | IdentifyTask | VerifyTask:
    """The task ``task.kind`` around ``loop``; ``home_z`` [m] is home's NED z (the ground the task knows);
    ``yaw_limit`` [rad]: the largest yaw step the verify task may fly (None: its configured amplitude)."""

    def hover() -> HoverTask:
        return HoverTask(loop, home_z, task.altitude, task.target, task.yaw, None, task.climb_speed,
                         reach=task.reach)

    if task.kind == "hover":
        return hover()
    if task.kind == "slide":
        return SlideTask(loop, task.slide, home_z, task.yaw, drag=airframe.drag[0], reach=task.reach)
    if task.kind == "step":
        return StepTask(hover(), task.steps, task.step_hold, task.step_settle)
    if task.kind == "verify":  # η* and z_ρ steps in a hover (offboard verify)
        from offboard.tasks.verify import VerifyTask

        return VerifyTask(hover(), task.verify, yaw_limit)
    if task.kind == "identify":  # rate steps in a hover (offboard identify)
        from offboard.tasks.identify import IdentifyTask

        return IdentifyTask(hover(), task.identify)
    return LandTask(loop, home_z, task.land_speed, task.yaw)
