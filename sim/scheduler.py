"""The emulator's one scheduler: how far simulated time may advance at each wake-up of the event loop.

It serves four clocks with one rule set:

* real time (``speedup = 1``) and speedup K: simulated time follows ``t0_sim + (wall - t0_wall) * K``; when the
  process falls behind by more than ``0.25 * max(1, K)`` s (CPU starved) the origin is moved instead of bursting;
* ``max`` (``speedup = inf``): always one more chunk, the event loop reading the links in between;
* lockstep (:attr:`Scheduler.lockstep`, on top of either): while *engaged*, once a sample stamped ``tb`` (an
  ATTITUDE's time_boot_ms on the MAVLink API link; a ``vehicle_angular_velocity``'s timestamp_sample [µs] on
  PX4's Zenoh side: one source per run) has been handed to its link, simulated time stops there
  (:attr:`Scheduler.blocked`) until the client's setpoint stamped ``tb`` arrives (:meth:`Scheduler.answer`) or
  ``timeout`` seconds of **wall** time pass (:meth:`Scheduler.check_timeout`: counted, disengaged, free-running
  at the speedup until a stamped setpoint engages it again); a client that says it leaves
  (:meth:`Scheduler.release`) disengages it at once.

The answered setpoint is applied at ``t_delivered + client_delay`` of simulated time (then through the link's
incoming faults), so the client's compute time is a simulated delay, not the wall time it really took. See
docs/lockstep.md for the latency model and what is bit for bit.

Only the pacing and the lockstep timeout read the wall clock; nothing here draws random numbers.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

__all__ = ["DEFAULT_CLIENT_DELAY", "LockstepStats", "Scheduler"]

# The app's measured loop latency p50 at 250 Hz (ATTITUDE in -> setpoint out), README's benchmark table
# (``loop_250_p50_ms`` = 0.23 ms): the default simulated compute time of the client.
DEFAULT_CLIENT_DELAY = 0.00023  # s
_RECENT = 1024  # ATTITUDE stamps remembered for matching a setpoint that engages lockstep (4 s at 250 Hz:
# a client that lags behind a free-running emulator at --speedup max still engages it)


@dataclass
class LockstepStats:
    """Lockstep counters (``lockstep_wait_s`` is wall time [s], the others counts)."""

    lockstep_waits: int = 0  # times simulated time stopped for a client's setpoint
    lockstep_answers: int = 0  # of those, released by the stamped setpoint
    lockstep_timeouts: int = 0  # released by the wall-time timeout (then free-running)
    lockstep_engagements: int = 0  # free-run -> lockstep transitions (a stamped setpoint came)
    lockstep_noops: int = 0  # answers that were no-op setpoints (every field ignored: the app's --lockstep)
    lockstep_boot_timeouts: int = 0  # --lockstep-at-boot: no client within BOOT_HOLD_S of wall time
    lockstep_releases: int = 0  # the client said it leaves (then free-running, no timeout waited)
    lockstep_wait_s: float = 0.0  # wall time spent waiting [s]


class Scheduler:
    """Decides how far simulated time may advance (see the module docstring).

    Parameters
    ----------
    speedup : float
        Simulated seconds per wall second; ``math.inf`` for as fast as possible.
    tick_s : float
        Wall period [s] of the wake-ups in paced (finite speedup) mode.
    lockstep : bool
        Wait for the client's stamped setpoint after each ATTITUDE on the API link while engaged.
    timeout : float
        Wall time [s] one lockstep wait may last before the scheduler gives up and free-runs.
    client_delay : float
        Simulated compute time [s] of the client between an ATTITUDE and its setpoint.
    engaged : bool
        Start engaged (the first ATTITUDE already waits); default: free-run until a stamped setpoint comes.
    """

    def __init__(self, speedup: float, tick_s: float, lockstep: bool = False, timeout: float = 1.0,
                 client_delay: float = DEFAULT_CLIENT_DELAY, engaged: bool = False) -> None:
        self.speedup = speedup
        self.tick_s = tick_s
        self.lockstep = lockstep
        self.timeout = timeout
        self.client_delay = client_delay
        self.engaged = lockstep and engaged
        self.stats = LockstepStats()
        self.t0_sim = 0.0  # s, simulated time at the pacing origin
        self.t0_wall = 0.0  # s, wall (event-loop) time at the pacing origin
        # ATTITUDE stamp [ms] -> (simulated delivery time [s], held: simulated time waits for its answer)
        self._sent: OrderedDict[int, tuple[float, bool]] = OrderedDict()
        self._held = 0  # entries of _sent with held = True
        # the last _RECENT stamps answered (a client answers a stamp once), oldest first: an ordered set, so the
        # look-up for every ATTITUDE sent is O(1) (a deque's was a scan of 1024 stamps: 13 µs each, measured)
        self._answered: OrderedDict[int, None] = OrderedDict()
        self._wait_start: float | None = None  # wall time [s] the current wait began

    # ------------------------------------------------------------------ pacing
    @property
    def unpaced(self) -> bool:
        """True for ``--speedup max``."""
        return math.isinf(self.speedup)

    def start(self, t_sim: float, now_wall: float) -> None:
        """Set the pacing origin (at the start of the run)."""
        self.t0_sim, self.t0_wall = t_sim, now_wall

    def target(self, t_sim: float, now_wall: float, chunk: float) -> float:
        """Simulated time [s] the emulator should have reached at wall time ``now_wall`` [s].

        With an infinite speedup, ``t_sim + chunk``. Lockstep waits are applied by the caller (:attr:`blocked`)."""
        sp = self.speedup
        if math.isinf(sp):
            return t_sim + chunk
        target = self.t0_sim + (now_wall - self.t0_wall) * sp
        if target - t_sim > 0.25 * max(1.0, sp):  # fell behind (CPU starved): slow down, don't burst
            self.t0_sim, self.t0_wall = t_sim, now_wall
            target = t_sim + self.tick_s * sp
        return target

    # ------------------------------------------------------------------ lockstep
    @property
    def blocked(self) -> bool:
        """True while simulated time must not advance: an ATTITUDE was delivered and its setpoint is awaited."""
        return self._held > 0

    @property
    def deadline(self) -> float:
        """Wall time [s] at which the current wait times out (``inf`` when not waiting)."""
        return math.inf if self._wait_start is None else self._wait_start + self.timeout

    def attitude_delivered(self, tb: int, t_sim: float) -> None:
        """An ATTITUDE stamped ``tb`` [ms] was handed to the API link's socket at simulated ``t_sim`` [s]."""
        if not self.lockstep or tb in self._sent or tb in self._answered:
            return  # a stamp seen again (a client drops a sample with the time of the last one: never answered)
        held = self.engaged
        self._sent[tb] = (t_sim, held)
        self._held += held
        while len(self._sent) > _RECENT:
            old, (_, was_held) = next(iter(self._sent.items()))
            if was_held:  # keep what is awaited
                break
            del self._sent[old]

    def begin_wait(self, now_wall: float) -> None:
        """The emulator stopped for a setpoint (idempotent while the same wait lasts)."""
        if self._held and self._wait_start is None:
            self._wait_start = now_wall
            self.stats.lockstep_waits += 1

    def answer(self, tb: int, t_sim: float, now_wall: float, exact: bool = False) -> float | None:
        """A setpoint stamped ``tb`` [ms] (or ``tb + 1``, see below) arrived on the API link at simulated ``t_sim`` [s].

        Returns the simulated time [s] at which the client sent it (its ATTITUDE's delivery time plus
        ``client_delay``, never before ``t_sim``), or None when ``tb`` is no ATTITUDE stamp sent recently (then the
        setpoint is an ordinary message). ``exact``: the stamp must match as it is (a stamp in µs, PX4's uORB
        ``timestamp_sample`` over Zenoh: no rounding to allow for)."""
        if not self.lockstep:
            return None
        entry = self._sent.get(tb)
        if entry is None and exact:
            return None
        if entry is None:  # a client that truncates tb * 1e-3 * 1e3 (the app: 0.4 % of stamps) sends tb - 1
            tb += 1
            entry = self._sent.get(tb)
            if entry is None:
                return None
        t_delivered, _ = entry
        while self._sent:  # this one and every older one are answered (or skipped by the client)
            k, (_, held) = self._sent.popitem(last=False)
            self._held -= held
            self._answered[k] = None
            if len(self._answered) > _RECENT:
                self._answered.popitem(last=False)
            if k == tb:
                break
        if not self.engaged:
            self.engaged = True
            self.stats.lockstep_engagements += 1
        if self._wait_start is not None and not self._held:
            self.stats.lockstep_answers += 1
            self._end_wait(now_wall)
        return max(t_sim, t_delivered + self.client_delay)

    def sent_time(self, tb: int, t_sim: float) -> float | None:
        """When a client would have sent a message stamped ``tb`` that does not answer the wait (PX4's
        ``vehicle_thrust_setpoint`` beside the torque setpoint that does): the sample's delivery time plus
        ``client_delay``, never before ``t_sim`` [s]; None for a stamp not awaited."""
        entry = self._sent.get(tb) if self.lockstep else None
        return None if entry is None else max(t_sim, entry[0] + self.client_delay)

    def check_timeout(self, t_sim: float, now_wall: float) -> bool:
        """Give up the current wait once ``timeout`` [s] of wall time passed: counted, disengaged, and the pacing
        restarts from (``t_sim``, ``now_wall``). Returns True if it timed out now."""
        if self._wait_start is None or now_wall < self._wait_start + self.timeout:
            return False
        self.stats.lockstep_timeouts += 1
        self._disengage(t_sim, now_wall)
        return True

    def release(self, t_sim: float, now_wall: float) -> None:
        """The client leaves (it said so): disengage now, as a timeout would, without waiting for one; counted in
        ``lockstep_releases``. A stamped setpoint engages lockstep again."""
        if not self.lockstep:
            return
        self.stats.lockstep_releases += 1
        self._disengage(t_sim, now_wall)

    def _disengage(self, t_sim: float, now_wall: float) -> None:
        """Free-run from (``t_sim``, ``now_wall``): nothing sent is awaited any more, the current wait (if any)
        ends, and the pacing restarts from now."""
        self.engaged = False
        self._sent = OrderedDict((k, (t, False)) for k, (t, _) in self._sent.items())
        self._held = 0
        if self._wait_start is not None:
            self._end_wait(now_wall)
        self.t0_sim, self.t0_wall = t_sim, now_wall

    def _end_wait(self, now_wall: float) -> None:
        assert self._wait_start is not None
        waited = max(0.0, now_wall - self._wait_start)
        self.stats.lockstep_wait_s += waited
        self.t0_wall += waited  # a wait is lost wall time: no catch-up burst afterwards (paced modes)
        self._wait_start = None
