"""The NaN / Inf cells of the fault matrix: every field the app reads from the vehicle, NaN, +Inf and -Inf, against
the pure control cycle (:class:`offboard.flight.cycle.ControlCycle`) of a hover and of a slide, built by the
supervisor's own factories.

Two ways in, both asserted for every field and value:

* through the telemetry state, as the backend hands samples to the supervisor: the sample is refused
  (``update_*`` returns False with the field named; the supervisor fails safe on it), the state keeps the last
  good sample, and the next cycle's setpoint is finite;
* straight into the cycle, as if a bad value had got past the state: the cycle returns a Failsafe or raises what
  the supervisor fails safe on, never a setpoint with a non-finite value.

HOME_POSITION and the motor outputs are read too: a non-finite home is ignored (the supervisor keeps the one it
has), a non-finite motor report is ignored (the observer keeps the last one).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from offboard.flight.cycle import Failsafe
from offboard.output.adapters import Setpoint
from offboard.output.thrust import SetpointError
from offboard.physics.idapbc import ControllerInputError
from offboard.physics.params import ParameterError
from offboard.records.record import CycleRecord
from offboard.tasks.factory import make_task
from offboard.telemetry.state import HEARTBEAT, Attitude, LocalPosition, MotorReport, ToolWrench
from offboard.vehicle.personality import personality_from_heartbeat
from tests.e2e.harness import app_for
from tests.faults.cells import Cell, record

BAD = (math.nan, math.inf, -math.inf)
T0 = 10.0
FIELDS = {
    "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "FT_SENSOR": ("fx", "fy", "fz", "tx", "ty", "tz"),
    "HOME_POSITION": ("z",),
    "motor outputs": ("thrust", "tau_x", "tau_y", "tau_z"),
}
TASK_ARGS = {"hover": ("--task", "hover", "--wrench", "observer"),
             "slide": ("--task", "slide", "--wrench", "sensor", "--desired", "config/desired/slide.toml")}
CELLS = [Cell(f"nonfinite-{msg.replace(' ', '-').lower()}", task, "cycle",
              f"NaN, +Inf, -Inf in each of {', '.join(fields)}", ("refused",),
              "a non-finite input never reaches a setpoint: the sample is refused (the supervisor fails safe) or "
              "ignored (home, motor outputs), and a bad value forced into the cycle gives a failsafe")
         for task in ("hover", "slide") for msg, fields in FIELDS.items()]


def _sup(tmp_path: Path, task: str) -> Any:
    app = app_for(["--connect", "udpout://127.0.0.1:9", *TASK_ARGS[task]], tmp_path / task)
    app.cycle = app.make_cycle(personality_from_heartbeat(12))
    app.cycle.task = make_task(app.cfg.task, app.cfg.airframe, app.new_position_loop(), 0.0)
    app.cycle.start_task()
    st = app.state
    assert st.update_position(LocalPosition(T0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1, 1, "LOCAL_POSITION_NED")), 0)
    assert st.update_wrench(ToolWrench(T0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1, 158, "DEBUG_FLOAT_ARRAY")), 0)
    assert st.update_motors(MotorReport(T0, 10.0, (0.0, 0.0, 0.0)))
    st.stamp(HEARTBEAT, T0)
    assert st.update_attitude(_att(T0), 0.0)
    return app


def _att(t: float, euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)) -> Attitude:
    return Attitude(t, euler, rates, (1, 1, "ATTITUDE"))


def _finite(res: Any) -> bool:
    if isinstance(res, CycleRecord):
        return all(math.isfinite(v) for v in res.setpoint)
    if isinstance(res, Setpoint):
        return all(math.isfinite(v) for v in res.values)
    return isinstance(res, Failsafe)


def _forced(app: Any, res_of: Any) -> str:
    """The cycle's answer to a forced bad input: "failsafe" (a Failsafe or an exception the supervisor fails
    safe on) or "SETPOINT" (a bug: a setpoint came out)."""
    try:
        res = res_of()
    except (ControllerInputError, SetpointError, ParameterError):
        return "failsafe"
    if isinstance(res, Failsafe):
        return "failsafe"
    assert _finite(res), f"a non-finite setpoint came out: {res}"
    return "finite"


@pytest.mark.parametrize("cell", CELLS, ids=lambda c: c.id)
def test_nonfinite_cell(cell: Cell, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    msg = next(m for m in FIELDS if cell.name == f"nonfinite-{m.replace(' ', '-').lower()}")
    tried = refused = forced_failsafe = 0
    for i, field in enumerate(FIELDS[msg]):
        for bad in BAD:
            app = _sup(tmp_path, cell.task)
            st, cycle = app.state, app.cycle
            t = T0 + 0.004
            tried += 1
            if msg == "ATTITUDE":
                e, r = [0.0] * 3, [0.0] * 3
                (e if i < 3 else r)[i % 3] = bad
                sample = _att(t, tuple(e), tuple(r))
                assert not st.update_attitude(sample, 0.0) and "non-finite ATTITUDE" in (st.fault or "")
                refused += 1
                assert st.attitude is not None and st.attitude.t == T0
                forced = _forced(app, lambda s=sample, c=cycle, x=st: c.step(s, x))
            elif msg == "LOCAL_POSITION_NED":
                p, v = [0.0, 0.0, -1.0], [0.0] * 3
                (p if i < 3 else v)[i % 3] = bad
                pos = LocalPosition(t, tuple(p), tuple(v), (1, 1, msg))
                assert not st.update_position(pos, 0.0) and "non-finite LOCAL_POSITION_NED" in (st.fault or "")
                refused += 1
                assert _finite(cycle.step(_att(t), st))
                st.position = pos  # forced past the state's guard
                forced = _forced(app, lambda c=cycle, x=st, tt=t: c.step(_att(tt + 0.004), x))
            elif msg == "FT_SENSOR":
                f, tq = [0.0] * 3, [0.0] * 3
                (f if i < 3 else tq)[i % 3] = bad
                w = ToolWrench(t, tuple(f), tuple(tq), (1, 158, "DEBUG_FLOAT_ARRAY"))
                assert not st.update_wrench(w, 0.0) and "non-finite force/torque" in (st.fault or "")
                refused += 1
                assert _finite(cycle.step(_att(t), st))
                st.wrench = w
                forced = _forced(app, lambda c=cycle, x=st, tt=t: c.step(_att(tt + 0.004), x))
            elif msg == "HOME_POSITION":
                app.cycle = None  # home is taken only before the task exists
                app.home_z = -0.5
                app.on_home(bad)
                assert app.home_z == -0.5
                refused += 1
                app.cycle = cycle
                forced = "ignored"
            else:
                vals = [10.0, 0.0, 0.0, 0.0]
                vals[i] = bad
                before = st.motors
                assert not st.update_motors(MotorReport(t, vals[0], (vals[1], vals[2], vals[3])))
                assert st.motors is before
                refused += 1
                assert _finite(cycle.step(_att(t), st))
                forced = "ignored"
            assert forced in ("failsafe", "ignored") or (forced == "finite" and msg in ("FT_SENSOR",)
                                                         and cell.task == "hover"), (field, bad, forced)
            forced_failsafe += forced == "failsafe"
    assert refused == tried
    record(cell, "refused", True, tried=tried, refused=refused, forced_into_cycle_failsafe=forced_failsafe)
