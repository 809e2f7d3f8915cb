"""In-process helpers: an Emulator without sockets, stepped by hand (fast, deterministic unit tests)."""

from __future__ import annotations

from collections.abc import Callable

from sim.emulator.config import EmulatorConfig
from sim.emulator.emulator import Emulator
from sim.emulator.world import World


def make(autopilot: str = "px4", world: World | None = None, **cfg) -> Emulator:
    """An in-process emulator; the ideal world unless ``ideal=False`` (these tests check the personalities)."""
    cfg.setdefault("ideal", True)
    return Emulator(EmulatorConfig(autopilot=autopilot, gcs=None, **cfg), world=world or World())


def run(emu: Emulator, seconds: float, every: Callable[[Emulator], None] | None = None, period: float = 0.02) -> None:
    """Step ``seconds`` of simulated time, calling ``every(emu)`` each ``period`` [s] (a client's setpoints)."""
    end = emu.t + seconds
    n = max(1, round(period / emu.dt))
    while emu.t < end - 0.5 * emu.dt:
        if every is not None and emu.k % n == 0:
            every(emu)
        emu.step()


def rates_sp(thrust: float, rates: tuple[float, float, float] = (0.0, 0.0, 0.0), mask: int = 128):
    def send(emu: Emulator) -> None:
        emu.ap.attitude_target(mask, (1.0, 0.0, 0.0, 0.0), rates, thrust, (0.0, 0.0, 0.0), emu.t)
    return send


def z(emu: Emulator) -> float:
    return emu.body.flat[2]


def vz(emu: Emulator) -> float:
    return emu.body.flat[5]
