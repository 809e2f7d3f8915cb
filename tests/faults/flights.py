"""Closed-loop cells of the fault matrix: one short lockstep flight of the app against the real emulator with a
link fault (:mod:`sim.faults`) on the API link, both directions.

Each flight is the app in process (:func:`tests.e2e.harness.app_for`) and the emulator as a subprocess in
lockstep (:func:`tests.e2e.harness.start_vehicle`); the truth link gives the physical figures. Every setpoint the
app hands to the link is checked finite on its way out (:class:`SetpointWatch`).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.tasks.slide import tip_position
from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, Truth, app_for, start_vehicle

HOVER_ARGS = ("--task", "hover", "--arm", "--duration", "2", "--altitude", "1")
SLIDE_ARGS = ("--task", "slide", "--wrench", "sensor", "--arm", "--desired", "config/desired/slide.toml",
              "--task-file", "tests/golden/inputs/slide_short.toml")
SLIDE_WORLD = ("--world", "tests/e2e/worlds/ceiling.toml")


@dataclass
class SetpointWatch:
    """Counts the setpoints the app sends and the non-finite ones among them (there must be none)."""

    sent: int = 0
    nonfinite: int = 0

    def wrap(self, backend: Any) -> None:
        send = backend.send

        def checked(sp: Any) -> None:
            self.sent += 1
            if not all(math.isfinite(v) for v in sp.values):
                self.nonfinite += 1
            send(sp)

        backend.send = checked


@dataclass
class FlightResult:
    """What one cell's flight gave: exit code and reason, the figures, the counters of what was refused."""

    code: int
    reason: str
    summary: dict[str, Any]
    emu_stats: dict[str, float]
    watch: SetpointWatch
    figures: dict[str, float] = field(default_factory=dict)


async def fly(tmp_path: Path, task: str, fault: str = "", emu_extra: tuple[str, ...] = (),
              app_extra: tuple[str, ...] = (), cut_s: float = 0.0) -> FlightResult:
    """Fly ``task`` ("hover" or "slide") in lockstep with ``fault`` (a :func:`sim.faults.parse_fault_spec` string,
    "" none); ``cut_s`` > 0 cuts the API link both ways for that long (simulated seconds) once the task is in its
    hold (hover) or slide phase."""
    # the clean world (docs/realworld.md): a cell's subject is the link fault, and its bounds those of the clean
    # flight (the realistic world's estimate alone wanders up to ~1 m from the truth)
    emu_args = [*IDEAL, *(SLIDE_WORLD if task == "slide" else ()), *emu_extra]
    if fault:
        emu_args += ["--fault", f"api:{fault}"]
    async with start_vehicle(*emu_args) as emu:
        truth = await Truth.open(emu.truth_url)
        argv = ["--connect", emu.api_url, "--truth", emu.truth_url, *(HOVER_ARGS if task == "hover" else SLIDE_ARGS),
                *IDEAL_VEHICLE, *app_extra]
        app = app_for(argv, tmp_path)
        watch = SetpointWatch()
        orig_open = app.backend.open

        async def open_and_watch(sink: Any) -> None:
            await orig_open(sink)
            watch.wrap(app.backend)

        app.backend.open = open_and_watch  # type: ignore[method-assign]
        flight = asyncio.ensure_future(app.run())
        if cut_s > 0:
            phase = "hold" if task == "hover" else "slide"
            waiting = asyncio.ensure_future(truth.wait(
                lambda s: app.last_record is not None and app.last_record.phase == phase))
            await asyncio.wait([flight, waiting], return_when=asyncio.FIRST_COMPLETED)
            if waiting.done() and not flight.done():
                await truth.cut(0, cut_s)
            waiting.cancel()
        code = await flight
        stats = await truth.stats()
        truth.close()
    s = app.stats.summary()
    figures: dict[str, float] = {}
    if s.get("truth_error_max_m") is not None:
        figures["truth_error_max_m"] = s["truth_error_max_m"]
    if s.get("position_error_max_m") is not None:
        figures["position_error_max_m"] = s["position_error_max_m"]
    if task == "slide" and app.task is not None and app.task.name == "slide":
        figures.update(_slide_figures(app, truth))
    figures["max_tilt_rad"] = app.stats.max_tilt
    return FlightResult(code, app.stats.exit_reason, s, stats, watch, figures)


def _slide_figures(app: Any, truth: Truth) -> dict[str, float]:
    """The slide's figures from the truth: between 'slide' and 'release' for a completed slide; from 'push' to the
    end of the flight for one that aborted to its 'hold' (how fast it ran off, how deep the tip went)."""
    phases = dict((ph, t) for t, ph in reversed(app.stats.extra.get("phases", [])))
    if "slide" in phases and "release" in phases:
        during = [s for s in truth.samples if phases["slide"] <= s.t < phases["release"]]
    elif "push" in phases and "hold" in phases:
        during = [s for s in truth.samples if phases["push"] <= s.t]
    else:
        return {}
    if not during:
        return {}
    d = app.cfg.task.slide.tool_offset
    ceiling = app.task.home_z - app.cfg.task.slide.ceiling_height
    return {"slide_length_m": during[-1].position[0] - during[0].position[0],
            "slide_speed_max_mps": max(s.velocity[0] for s in during),
            "contact_force_min_n": min(s.contact_force_body[2] for s in during),
            "penetration_max_m": max(-(tip_position(s.position, truth.euler(s), d)[2] - ceiling) for s in during)}
