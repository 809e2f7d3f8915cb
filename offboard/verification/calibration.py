"""The rates path's rate-loop gains, from a verification: what to put in the vehicle file so the body is the asked one.

On the rates output the law's torque τ̄ reaches the vehicle as a rate setpoint, ω_sp = ω + T_r J⁻¹τ̄ / g
(:class:`offboard.output.rates.PiRateSetpoint`): the model assumes the autopilot's rate loop turns a rate error e
into the angular acceleration g e / T_r. A real loop's proportional gain is set by its own tuning (PX4
MC_ROLLRATE_P × MC_ROLLRATE_K, ArduPilot ATC_RAT_RLL_P, in normalised units times a torque per unit the app does
not know), so it realises some other fraction of the asked acceleration, and the body comes out heavier (a
fraction below 1) or lighter by that fraction: N̂ ≈ N / gain. ``offboard verify`` measures that fraction per axis
on every flight (its loop line's "realised/asked acceleration", :func:`offboard.verification.timing`): with the
vehicle file's gains g_file in effect, the loop's own is g_file × measured, and asking with it makes the realised
acceleration the asked one.

The gain is a property of the autopilot's rate loop, not of the body: it is kept per autopilot
(``[rate_loop] gains_px4`` / ``gains_ardupilot``) and only on the rates output (the actuator, torque and motor
outputs have no rate loop; there the same measured fraction is a wrong J or torque gain, which verify must keep in
the body it reports). docs/verify.md, "The rate loop's gain".
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.config.airframe import RATE_GAIN_RANGE as GAIN_RANGE

__all__ = ["RateGains", "rate_gains", "write_rate_gains"]

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class RateGains:
    """The rate-loop gains a verification measured, and the ones to write.

    Attributes
    ----------
    measured : 3 floats
        Realised / asked angular acceleration per axis (roll, pitch, yaw) as flown, with ``in_effect``.
    in_effect : 3 floats
        The vehicle file's gains the flight asked with (1 where the file has none).
    calibrated : 3 floats
        ``in_effect × measured``, rounded to 0.001: the loop's own gain against J/T_r.
    autopilot : str or None
        ``"px4"`` / ``"ardupilot"`` when known (the flight's), None for a record verified from its CSV.
    problem : str or None
        Why these gains should not be written (an axis not measured, a gain outside the file's range); None: fit.
    """

    measured: tuple[float, float, float]
    in_effect: tuple[float, float, float]
    calibrated: tuple[float, float, float]
    autopilot: str | None
    problem: str | None

    @property
    def key(self) -> str:
        """The vehicle file's entry (``gains_px4``; ``gains_<autopilot>`` when the autopilot is not known)."""
        return f"gains_{self.autopilot if self.autopilot in ('px4', 'ardupilot') else '<autopilot>'}"

    def line(self) -> str:
        """The report's line: the entry to set and why, or why not."""
        m = " / ".join(f"{x:.3f}" for x in self.measured)
        if self.problem is not None:
            return f"  rate loop gains: not calibrated ({self.problem})"
        entry = "[" + ", ".join(f"{x:.3f}" for x in self.calibrated) + "]"
        now = "[" + ", ".join(f"{x:g}" for x in self.in_effect) + "]"
        return (f"  rate loop gains: realised/asked acceleration {m} with {self.key} = {now}: set "
                f"[rate_loop] {self.key} = {entry} to ask what the loop realises (--write-rate-gains writes it "
                f"when verify flies; docs/verify.md)")

    def as_dict(self) -> dict[str, Any]:
        return {"measured": list(self.measured), "in_effect": list(self.in_effect),
                "calibrated": list(self.calibrated), "autopilot": self.autopilot, "key": self.key,
                "problem": self.problem}


def rate_gains(loop: dict[str, dict[str, Any]], in_effect: Sequence[float],
               autopilot: str | None = None) -> RateGains:
    """The gains of a verification's ``loop`` (:attr:`Verification.loop`) flown with ``in_effect`` on the rates path.

    Parameters
    ----------
    loop : dict
        Per axis the loop as measured; ``actuation_gain`` is the realised / asked angular acceleration.
    in_effect : 3 floats
        The gains of the vehicle file the flight used (``Airframe.rate_gains(autopilot)``; ones when unknown).
    autopilot : str, optional
        The flight's autopilot (``"px4"`` / ``"ardupilot"``); otherwise the gains have a problem (which file entry
        they belong to, and which gains were in effect, are not known).
    """
    g = tuple(float(x) for x in in_effect)
    if len(g) != 3:
        raise ValueError(f"in_effect must be 3 gains, got {in_effect!r}")
    measured = []
    missing = []
    for a in AXES:
        v = (loop.get(a) or {}).get("actuation_gain")
        if v is None or not math.isfinite(v) or v <= 0.0:
            missing.append(a)
            measured.append(math.nan)
        else:
            measured.append(float(v))
    cal = tuple(round(g[i] * measured[i], 3) if math.isfinite(measured[i]) else math.nan for i in range(3))
    problem = None
    if missing:
        problem = f"the loop was not measured on {', '.join(missing)}: fly every axis on the rates output"
    elif not all(GAIN_RANGE[0] <= x <= GAIN_RANGE[1] for x in cal):
        problem = (f"the gains {list(cal)} fall outside [{GAIN_RANGE[0]:g}, {GAIN_RANGE[1]:g}]: the vehicle file's "
                   "J or rate loop (time_constants) is far off; identify it first (offboard identify)")
    elif autopilot not in ("px4", "ardupilot"):
        problem = ("the record's autopilot is not known: give --autopilot px4|ardupilot, whose [rate_loop] gains "
                   "the record flew with")
    return RateGains(tuple(measured), g, cal, autopilot, problem)  # type: ignore[arg-type]


def write_rate_gains(path: str | Path, gains: RateGains) -> tuple[float, float, float]:
    """Put ``gains.calibrated`` into ``[rate_loop] gains_<autopilot>`` of the vehicle file at ``path``.

    Only that entry changes (rewritten in place, its trailing comment kept; added at the top of ``[rate_loop]``
    when missing); the result is validated as a vehicle file before it replaces the old one.

    Raises
    ------
    ValueError
        When the gains have a problem, the autopilot is not known, or the file is not a valid vehicle file after.
    OSError, tomllib.TOMLDecodeError
        When the file cannot be read, parsed or written.
    """
    import contextlib
    import os

    from offboard.identification.identify import _check_vehicle_text, with_entry

    if gains.problem is not None:
        raise ValueError(f"rate loop gains not written: {gains.problem}")
    if gains.autopilot not in ("px4", "ardupilot"):
        raise ValueError("rate loop gains not written: the flight's autopilot is not known (a record verified from "
                         "its CSV): set [rate_loop] gains_<autopilot> by hand")
    p = Path(path)
    text = p.read_text(encoding="utf-8")
    tomllib.loads(text)  # a file that does not parse is refused before anything is changed
    key = f"gains_{gains.autopilot}"
    new_text = with_entry(text, "rate_loop", key, "[" + ", ".join(f"{x:.3f}" for x in gains.calibrated) + "]",
                          "offboard verify --write-rate-gains")
    _check_vehicle_text(p, new_text, key)
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(new_text, encoding="utf-8")
        os.replace(tmp, p)
    except OSError:
        with contextlib.suppress(OSError):  # a full disk or a read-only folder: no half-written file left beside it
            tmp.unlink(missing_ok=True)
        raise
    return gains.calibrated
