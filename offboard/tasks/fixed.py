"""Fixed input: a given high-level input z (constant or a function of time) and a fixed η*, no outer loop.

The paper's simulations (Sec. V) drive the law with such a z (e.g. z = 0, or z_ρ = m g) and the desired body's
own attitude; :mod:`sim.closed_loop` flies its scenarios through the control cycle with this task.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.physics.rotations import Vec3
from offboard.tasks.base import TaskInput, TaskOutput

__all__ = ["FixedInputTask", "ZInput"]

ZInput = Sequence[float] | Callable[[float], Sequence[float]]
"""High-level input z = (z_ρ [N], z_τ [rad/s²] × 3): constant, or a function of vehicle time [s]."""

_NO_TARGET: Vec3 = (math.nan, math.nan, math.nan)


class FixedInputTask:
    """Give the law a fixed or time-varying z and a fixed η*; the task never ends and holds no position.

    Parameters
    ----------
    z : 4 floats or callable
        z = (z_ρ [N], z_τ [rad/s²] × 3), or ``z(t)`` returning it at vehicle time t [s] (its finiteness is
        checked by the law, which raises :class:`~offboard.physics.idapbc.ControllerInputError`).
    attitude : Vec3
        η* [rad] ZYX sent every cycle (validated by the law: finite, |φ*| and |θ*| < 1.2 rad).

    Raises
    ------
    ParameterError
        For a constant z that is not 4 finite numbers, or an η* that is not 3 finite numbers.

    Notes
    -----
    The output's ``target`` is NaN: there is no position reference (no hover figures either).
    """

    name = "fixed"
    hover_figures = False
    reached_at = None  # the task never ends by itself and has no hover point

    def __init__(self, z: ZInput, attitude: Sequence[float]) -> None:
        att = tuple(float(v) for v in attitude)
        if len(att) != 3 or not all(math.isfinite(v) for v in att):
            raise ParameterError(f"eta* must be 3 finite numbers [rad] (ZYX), got {attitude!r}")
        self.attitude: Vec3 = att  # type: ignore[assignment]
        self._z_fn: Callable[[float], Sequence[float]] | None = None
        self._const: TaskOutput | None = None
        if callable(z):
            self._z_fn = z
        else:
            zc = tuple(float(v) for v in z)
            if len(zc) != 4 or not all(math.isfinite(v) for v in zc):
                raise ParameterError(f"z must be 4 finite numbers (z_rho [N], z_tau [rad/s^2] x 3), got {z!r}")
            self._const = TaskOutput(zc, self.attitude, self.name, _NO_TARGET)  # type: ignore[arg-type]

    @classmethod
    def of_desired(cls, desired: DesiredPhysics, z: ZInput) -> FixedInputTask:
        """The task holding the desired body's own η* (``desired.attitude``)."""
        return cls(z, desired.attitude)

    @property
    def heading(self) -> float:
        """ψ* [rad]: the yaw of the fixed η*."""
        return self.attitude[2]

    def set_heading(self, yaw: float) -> str:
        """Refused: η* is fixed by whoever set up the task."""
        return f"IDA_ATT_Y refused: task {self.name} holds a fixed eta* (heading {self.attitude[2]:.3f} rad)"

    def z_at(self, t: float) -> tuple[float, ...]:
        """z at vehicle time ``t`` [s]."""
        if self._const is not None:
            return self._const.z
        assert self._z_fn is not None
        return tuple(self._z_fn(t))

    def update(self, inp: TaskInput) -> TaskOutput:
        """z at vehicle time ``inp.t`` and the fixed η* (a constant z returns one and the same output)."""
        if self._const is not None:
            return self._const
        return TaskOutput(self.z_at(inp.t), self.attitude, self.name, _NO_TARGET)  # type: ignore[arg-type]
