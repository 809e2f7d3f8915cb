"""Achieved against requested message rates, measured on the vehicle clock.

A vehicle may accept a SET_MESSAGE_INTERVAL and still send less (PX4 caps a stream by its link's data rate, a
router drops, a serial link saturates). :class:`StreamRates` measures each requested stream over a window of
vehicle time that starts ``settle`` seconds after the request (the vehicle's streams change at the request):
the rate of the samples in the window is (n − 1) / (t_last − t_first), exact for a periodic stream whatever its
phase. A stream below ``tolerance`` × its requested rate is a shortfall, named once per stream.

In flight, :class:`RateTap` sits between a backend and the supervisor (:class:`~offboard.vehicle.backend.
SampleSink`): it counts every sample on its way through and says each shortfall as a warning line once the
stream's window is complete; ``offboard check`` uses :class:`StreamRates` on every message of the vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from offboard.physics.params import ParameterError

__all__ = ["RateTap", "StreamRates", "StreamTally"]

STREAM_NAMES = {"attitude": "ATTITUDE", "position": "LOCAL_POSITION_NED", "landed": "EXTENDED_SYS_STATE",
                "home": "HOME_POSITION", "ft_sensor": "FT_SENSOR", "motors": "motor outputs"}


@dataclass
class StreamTally:
    """One requested stream: its samples in the measuring window (vehicle time [s])."""

    name: str
    requested_hz: float
    start: float  # vehicle time [s] from which samples count (request + settle)
    window: float  # length [s] of the measuring window from the first sample
    first: float = math.nan
    last: float = math.nan
    n: int = 0
    said: bool = False

    def add(self, t: float) -> None:
        if not math.isfinite(t) or t < self.start:
            return
        if self.n == 0:
            self.first = t
        elif t > self.first + self.window or t < self.last:
            return  # past the window, or out of order
        self.last = t
        self.n += 1

    def complete(self, now: float) -> bool:
        """The window has passed (``now`` [s] of vehicle time), with or without samples."""
        return math.isfinite(now) and now >= (self.first if self.n else self.start) + self.window

    @property
    def achieved_hz(self) -> float | None:
        """(n − 1) / span [Hz]; None with fewer than 3 samples (0.0 when there were none)."""
        if self.n == 0:
            return 0.0
        span = self.last - self.first
        if self.n < 3 or span <= 0.0:
            return None
        return (self.n - 1) / span


class StreamRates:
    """Requested streams and the rates achieved (see the module docstring).

    Parameters
    ----------
    window : float
        Least length [s of vehicle time] of each stream's measuring window, > 0; a slow stream's window holds at
        least three of its periods (a 1 Hz stream: 3 s).
    settle : float
        Time [s] after the request before samples count, >= 0.
    tolerance : float
        Least achieved / requested ratio that is no shortfall, in (0, 1].
    """

    def __init__(self, window: float = 2.0, settle: float = 0.5, tolerance: float = 0.8) -> None:
        if not (math.isfinite(window) and window > 0.0):
            raise ParameterError(f"rate window must be > 0 s, got {window!r}")
        if not (math.isfinite(settle) and settle >= 0.0):
            raise ParameterError(f"rate settle time must be >= 0 s, got {settle!r}")
        if not (math.isfinite(tolerance) and 0.0 < tolerance <= 1.0):
            raise ParameterError(f"rate tolerance must be in (0, 1], got {tolerance!r}")
        self.window = window
        self.settle = settle
        self.tolerance = tolerance
        self.tallies: dict[str, StreamTally] = {}

    def expect(self, streams: Iterable[tuple[str, float]], t_request: float) -> None:
        """The streams (key, rate [Hz]) were requested at vehicle time ``t_request`` [s]."""
        for key, hz in streams:
            hz = float(hz)
            window = max(self.window, 3.0 / hz) if hz > 0.0 else self.window
            self.tallies[key] = StreamTally(STREAM_NAMES.get(key, key), hz, t_request + self.settle, window)

    def sample(self, key: str, t: float) -> None:
        """One sample of stream ``key`` stamped ``t`` [s of vehicle time] (ignored when not expected)."""
        tally = self.tallies.get(key)
        if tally is not None:
            tally.add(t)

    def shortfall(self, key: str) -> str | None:
        """Why stream ``key`` falls short of its request (None: it does not, or not known yet)."""
        tally = self.tallies[key]
        got = tally.achieved_hz
        if got is None or got >= self.tolerance * tally.requested_hz:
            return None
        if tally.n == 0:
            return f"{tally.name}: requested {tally.requested_hz:g} Hz, none received in {tally.window:g} s"
        return (f"{tally.name}: requested {tally.requested_hz:g} Hz, the vehicle sends {got:.1f} Hz "
                f"({100.0 * got / tally.requested_hz:.0f} %)")

    def due(self, now: float) -> list[str]:
        """The shortfalls of the streams whose window has passed by ``now`` [s], each said once."""
        out = []
        for key, tally in self.tallies.items():
            if tally.said or not tally.complete(now) or tally.n == 0:
                continue  # a stream not heard yet (a late estimate) is judged once it comes, and at the end
            tally.said = True
            why = self.shortfall(key)
            if why is not None:
                out.append(why)
        return out

    def summary(self) -> dict[str, Any]:
        """Per stream: requested and achieved rate [Hz], samples counted, and the shortfall (None: none)."""
        out = {}
        for key, tally in self.tallies.items():
            got = tally.achieved_hz
            out[key] = {"message": tally.name, "requested_hz": tally.requested_hz,
                        "achieved_hz": None if got is None else round(got, 2), "samples": tally.n,
                        "shortfall": self.shortfall(key)}
        return out


class RateTap:
    """A :class:`~offboard.vehicle.backend.SampleSink` in front of ``sink`` that counts the samples of each stream
    into ``rates`` and says each shortfall once (``warning: …``) through ``sink.say``; everything else is
    ``sink``'s. ``now`` is the vehicle clock [s] for the samples that carry no stamp (landed, home)."""

    def __init__(self, sink: Any, rates: StreamRates, now: Callable[[], float]) -> None:
        self._sink = sink
        self._rates = rates
        self._now = now

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sink, name)

    def _count(self, key: str, t: float) -> None:
        self._rates.sample(key, t)
        for why in self._rates.due(t):
            self._sink.say(f"warning: stream shortfall: {why}; the flight's limits assume the requested rate "
                           "(offboard check measures every stream before a flight)")

    def on_attitude(self, att: Any, local: float, arrival: float) -> None:
        self._count("attitude", att.t)
        self._sink.on_attitude(att, local, arrival)

    def on_position(self, pos: Any, local: float) -> None:
        self._count("position", pos.t)
        self._sink.on_position(pos, local)

    def on_wrench(self, w: Any, local: float) -> None:
        self._count("ft_sensor", w.t)
        self._sink.on_wrench(w, local)

    def on_motors(self, m: Any) -> None:
        self._count("motors", m.t)
        self._sink.on_motors(m)

    def on_landed(self, landed: bool) -> None:
        self._count("landed", self._now())
        self._sink.on_landed(landed)

    def on_home(self, z: float) -> None:
        self._count("home", self._now())
        self._sink.on_home(z)
