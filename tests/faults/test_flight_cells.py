"""The flight cells of the fault matrix (:data:`tests.faults.cells.FLIGHT_CELLS`): the app against the real
emulator in lockstep with a link fault on the API link, hover (1 m, 2 s hold) and slide (the short slide of the
golden recordings on the ceiling world).

Each asserts: no crash (the run ends with a reason, not an error); no non-finite setpoint; its expected outcome
(complete within the task's bounds, fail safe naming the stale source, yield to the autopilot's own failsafe);
the fault really happened (the emulator's fault counters); the app never re-engaged (one "entering" only).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.faults.cells import FLIGHT_CELLS, Cell, record
from tests.faults.flights import FlightResult, fly

pytestmark = pytest.mark.e2e

HOVER_BOUND_M = 0.10  # m, max truth error in the hold (tests/e2e/test_hover.py's bound)


ABORT_SPEED_MPS = 1.0  # m/s, fastest x speed (truth) of an aborted slide: twice the bound the task judges filtered
ABORT_PENETRATION_M = 0.02  # m, deepest the tip may go into the ceiling in an aborted slide (bounced contact)


def outcome_of(r: FlightResult) -> str:
    """complete / abort / failsafe / yield / refused / error, from the exit code (and an abort's reason)."""
    if r.code == 3 and r.reason.startswith("task slide: abort"):
        return "abort"
    return {0: "complete", 3: "failsafe", 4: "yield", 2: "refused"}.get(r.code, "error")


def _within_bounds(cell: Cell, r: FlightResult) -> list[str]:
    """Why a completed flight is out of its bounds (empty: within)."""
    f, bad = r.figures, []
    if cell.task == "hover":
        if not r.reason.startswith("duration"):
            bad.append(f"ended {r.reason!r}")
        if not f.get("truth_error_max_m", 1e9) < HOVER_BOUND_M:
            bad.append(f"truth error {f.get('truth_error_max_m')} m")
    else:
        if r.reason != "task slide: complete":
            bad.append(f"ended {r.reason!r}")
        if not 0.8 * 0.3 <= f.get("slide_length_m", 0.0) <= 1.3 * 0.3:
            bad.append(f"slid {f.get('slide_length_m')} m of 0.3")
        if not f.get("slide_speed_max_mps", 1e9) <= 0.5:
            bad.append(f"speed {f.get('slide_speed_max_mps')} m/s")
        if not f.get("contact_force_min_n", 0.0) > 0.3:
            bad.append(f"contact lost ({f.get('contact_force_min_n')} N)")
        if not f.get("penetration_max_m", 1e9) < 0.01:
            bad.append(f"tip {f.get('penetration_max_m')} m into the ceiling")
    return bad


def _abort_bounds(r: FlightResult) -> list[str]:
    """Why an aborted slide was not a safe abort (empty: safe): it named the bound and stopped the run-off."""
    f, bad = r.figures, []
    named = ("beyond the bound", "contact lost", "past the slide length", "brought the stop forward")
    if not any(w in r.reason for w in named):
        bad.append(f"aborted for an unexpected reason: {r.reason}")
    if not f.get("slide_speed_max_mps", 0.0) <= ABORT_SPEED_MPS:
        bad.append(f"ran off at {f.get('slide_speed_max_mps')} m/s")
    if not f.get("penetration_max_m", 0.0) < ABORT_PENETRATION_M:
        bad.append(f"tip {f.get('penetration_max_m')} m into the ceiling")
    return bad


def _held_up(r: FlightResult) -> bool:
    """The emulator gave up waiting for the app in mid-flight (a lockstep timeout besides the one at the end: the
    app was descheduled for over 3 s of wall time, the e2e harness's lockstep timeout) and free-ran meanwhile."""
    return r.emu_stats.get("lockstep_timeouts", 0) >= 2


@pytest.mark.parametrize("cell", FLIGHT_CELLS, ids=lambda c: c.id)
async def test_flight_cell(cell: Cell, tmp_path: Path) -> None:
    r = await fly(tmp_path, cell.task, cell.spec, cut_s=cell.cut_s)
    outcome = outcome_of(r)
    st = r.emu_stats
    faults = {k: int(v) for k, v in st.items() if k.startswith("fault_") and v}
    entering = sum(1 for m in r.summary.get("messages", []) if m.startswith("entering "))
    problems: list[str] = []
    if r.watch.nonfinite:
        problems.append(f"{r.watch.nonfinite} non-finite setpoints")
    if outcome not in cell.expect:
        problems.append(f"{outcome} ({r.reason}); expected {' or '.join(cell.expect)}"
                        + (" (the emulator gave up waiting for the app in mid-flight and free-ran: a machine that "
                           "held the app up for over 3 s)" if _held_up(r) else ""))
    if entering > 1:
        problems.append("the app re-engaged")
    if (cell.spec or cell.cut_s) and not faults:
        problems.append(f"the fault {cell.spec or 'cut'} never acted")
    if outcome == "complete":
        problems += _within_bounds(cell, r)
    elif outcome == "abort":
        problems += _abort_bounds(r)
    elif outcome == "failsafe" and not any(w in r.reason for w in ("stale", "ATTITUDE", "tilt", "HEARTBEAT")):
        problems.append(f"failsafe for an unexpected reason: {r.reason}")
    elif outcome == "yield" and "mode changed to AUTO.LOITER" not in r.reason:
        problems.append(f"yielded for an unexpected reason: {r.reason}")
    bounded = outcome in ("complete", "abort")
    record(cell, outcome if not problems else f"{outcome}, out of bounds" if bounded else outcome,
           not problems, reason=r.reason, exit_code=r.code, setpoints=r.watch.sent, nonfinite=r.watch.nonfinite,
           phases=" ".join(p for _, p in r.summary.get("phases", [])), problems="; ".join(problems), **r.figures,
           **faults, refused=r.summary.get("binding", {}).get("refused_total", 0),
           reordered=sum(r.summary.get("telemetry_reordered", {}).values()),
           lockstep_timeouts=int(r.emu_stats.get("lockstep_timeouts", 0)))
    assert not problems, f"{cell.id}: {'; '.join(problems)}"
