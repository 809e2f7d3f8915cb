"""The identification task (offboard/identify_task.py) and its configuration (config.py, config/tasks/identify.toml).

The task is driven by a synthetic vehicle: attitude integrated from the body rates the task sends (or relaxing to
the hover task's η* when it sends none), position as the test sets it; the task sees no clock but ``inp.t``.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config import fly as cfgmod
from offboard.physics.params import ParameterError
from offboard.physics.rotations import euler_rate_matrix
from offboard.tasks.base import TaskInput
from offboard.tasks.hover import HoverTask
from offboard.tasks.identify import AXES, IdentifyParams, IdentifyTask, body_rates_from_euler, step_phases
from offboard.tasks.position_loop import PositionLoop

ROOT = Path(__file__).resolve().parents[2]
HOVER = (0.0, 0.0, -2.0)
DT = 0.004  # s, 250 Hz as the app's loop


def _task(**kw) -> IdentifyTask:
    loop = PositionLoop(1.0, 9.81, 2.0, 18.0)
    return IdentifyTask(HoverTask(loop, 0.0, 2.0, HOVER, 0.0), IdentifyParams(**kw))


class _Vehicle:
    """Attitude kinematics only: η̇ = T(η) ω with ω the task's body rates, else η relaxes to η* in 0.05 s."""

    def __init__(self) -> None:
        self.t = 0.0
        self.euler = np.zeros(3)
        self.position = np.array(HOVER)
        self.log: list[tuple[float, str, tuple | None]] = []

    def inp(self) -> TaskInput:
        return TaskInput(self.t, tuple(self.position), (0.0, 0.0, 0.0), tuple(self.euler))

    def fly(self, task: IdentifyTask, seconds: float, wobble: float = 0.0, until_done: bool = True):
        out = None
        for _ in range(int(seconds / DT)):
            out = task.update(self.inp())
            self.log.append((self.t, out.phase, out.body_rates))
            if out.done and until_done:
                return out
            if out.body_rates is not None:
                rate = np.array(euler_rate_matrix(tuple(self.euler))) @ np.array(out.body_rates)
            else:
                err = np.array(out.attitude) - self.euler
                rate = err / 0.05
            self.euler = self.euler + rate * DT
            self.t += DT
            if wobble:
                self.euler[0] = wobble * math.sin(2 * math.pi * 1.0 * self.t)
        return out


# ---------------------------------------------------------------------------------------------------- params
def test_defaults_valid_and_the_file_documents_them():
    p = IdentifyParams()
    assert p.amplitude == (0.5, 0.5, 0.4) and p.shape == "doublet" and p.repeats == 2
    with (ROOT / "config/tasks/identify.toml").open("rb") as fh:
        table = tomllib.load(fh)["identify"]
    assert IdentifyParams(**table) == p  # the file's values are the defaults
    assert set(table) == set(asdict(p))  # and it documents every parameter


def test_single_numbers_apply_to_every_axis():
    p = IdentifyParams(amplitude=0.3, step_length=0.5, hold_gain=0)
    assert p.amplitude == (0.3, 0.3, 0.3) and p.step_length == (0.5, 0.5, 0.5) and p.hold_gain == (0, 0, 0)


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"amplitude": (0, 0, 0)}, "amplitude is 0 on every axis"),
        ({"amplitude": (0.5, -0.1, 0.4)}, "amplitude must be 3 numbers in"),
        ({"amplitude": (0.5, 3.0, 0.4)}, "amplitude must be 3 numbers in"),
        ({"amplitude": "fast"}, "amplitude must be"),
        ({"step_length": (0.3, 0.3)}, "step_length must be 3 numbers"),
        ({"step_length": (0.3, 0.01, 1.0)}, "step_length must be 3 numbers in"),
        ({"shape": "chirp"}, "shape must be one of doublet, step"),
        ({"repeats": 0}, "repeats must be an integer in 1..10"),
        ({"repeats": 1.5}, "repeats must be an integer"),
        ({"repeats": True}, "repeats must be an integer"),
        ({"settle_time": math.nan}, "settle_time must be in"),
        ({"max_tilt": 2.0}, "max_tilt must be in"),
        ({"settle_tilt": 0.2, "max_tilt": 0.1}, "settle_tilt 0.2 rad must be below max_tilt 0.1 rad"),
        ({"settle_rate": 0.5, "max_rate": 0.4}, "settle_rate 0.5 rad/s must be below max_rate"),
        ({"settle_position": 0.5, "max_excursion": 0.3}, "settle_position 0.5 m must be below max_excursion"),
        ({"settle_position": 0.5, "max_vertical": 0.3}, "must be below max_vertical"),
        ({"hold_gain": (1, 1, 20)}, "hold_gain must be 3 numbers in"),
        ({"hold_rate": 0.0}, "hold_rate must be in"),
    ],
)
def test_bad_parameters_refused_with_the_rule(kw, msg):
    with pytest.raises(ParameterError, match=msg):
        IdentifyParams(**kw)


def test_excitation_shapes():
    p = IdentifyParams(amplitude=(0.5, 0.5, 0.4), step_length=(0.2, 0.2, 1.0))
    assert [p.excitation(0, t) for t in (0.0, 0.19, 0.21, 0.39, 0.41, 0.59)] == [0.5, 0.5, -0.5, -0.5, 0.0, 0.0]
    assert p.excitation(0, 0.61) is None
    assert p.excitation(2, 1.5, sign=-1.0) == pytest.approx(0.4)
    s = IdentifyParams(shape="step", step_length=0.2)
    assert [s.excitation(1, t) for t in (0.1, 0.3)] == [0.5, 0.0] and s.excitation(1, 0.41) is None
    assert p.peak_tilt(0) == pytest.approx(0.1)


def test_step_phases_in_order_and_axes_with_zero_amplitude_skipped():
    p = IdentifyParams(amplitude=(0.5, 0.0, 0.4), repeats=2)
    assert step_phases(p) == [("step_roll_1", 0, 1), ("step_roll_2", 0, 2), ("step_yaw_1", 2, 1),
                              ("step_yaw_2", 2, 2)]


@given(st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-3.0, 3.0)),
       st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)))
def test_body_rates_from_euler_invert_the_kinematics(euler, omega):
    """ω → η̇ = T(η) ω → two samples 0.1 ms apart → back to ω."""
    dt = 1e-4
    rate = np.array(euler_rate_matrix(euler)) @ np.array(omega)
    e0 = np.array(euler) - 0.5 * dt * rate
    e1 = np.array(euler) + 0.5 * dt * rate
    e1[2] = math.remainder(e1[2], 2 * math.pi)
    got = body_rates_from_euler(tuple(e1), tuple(e0), dt)
    np.testing.assert_allclose(got, omega, atol=1e-3)


# ---------------------------------------------------------------------------------------------------- the task
def _phases(log):
    seq = []
    for _, ph, _ in log:
        if not seq or seq[-1] != ph:
            seq.append(ph)
    return seq


def test_phase_sequence_and_clean_steps_on_a_synthetic_vehicle():
    task = _task(repeats=2)
    v = _Vehicle()
    out = v.fly(task, 60.0)
    assert out is not None and out.done and out.reason == "complete", out
    expect = ["goto", "settle"]
    for axis in AXES:
        for k in (1, 2):
            expect += [f"step_{axis}_{k}", f"return_{axis}_{k}"]
    assert _phases(v.log)[:-1] == expect and _phases(v.log)[-1] == "done"
    p = task.p
    assert [w[0] for w in task.windows] == [n for n, _, _ in step_phases(p)]
    for name, a, b in task.windows:
        i = AXES.index(name.split("_")[1])
        assert b - a == pytest.approx(3 * p.step_length[i], abs=2 * DT)  # doublet: +A, -A, 0
        rows = [r for t, ph, r in v.log if ph == name]
        assert all(r is not None for r in rows)
        sign = 1.0 if name.endswith("_1") else -1.0  # the sign alternates between repeats
        assert rows[0][i] == pytest.approx(sign * p.amplitude[i])
        assert min(r[i] for r in rows) == pytest.approx(-p.amplitude[i])
        assert max(r[i] for r in rows) == pytest.approx(p.amplitude[i])
        off = [abs(r[j]) for r in rows for j in range(3) if j != i]
        assert max(off) <= p.hold_rate  # the other axes: the attitude hold, bounded
    # between the steps the hover task flies (no body rates) for at least settle_time
    for t, ph, r in v.log:
        if ph.startswith("return_") or ph in ("hold", "settle", "done"):
            assert r is None, (t, ph)
    returns = {}
    for t, ph, _ in v.log:
        if ph.startswith("return_"):
            returns.setdefault(ph, [t, t])[1] = t
    assert all(b - a >= p.settle_time - DT for a, b in returns.values())


def test_zero_hold_gain_sends_zero_rate_on_the_other_axes():
    task = _task(repeats=1, amplitude=(0.5, 0.0, 0.0), hold_gain=0.0)
    v = _Vehicle()
    v.euler[1] = 0.02  # a pitch error the hold would correct
    v.fly(task, 30.0)
    rows = [r for _, ph, r in v.log if ph == "step_roll_1"]
    assert rows and all(r[1] == 0.0 and r[2] == 0.0 for r in rows)


def test_abort_on_position_excursion_during_a_step():
    task = _task()
    v = _Vehicle()
    for _ in range(int(30 / DT)):
        out = task.update(v.inp())
        v.t += DT
        if out.phase == "step_roll_1":
            v.position = np.array((1.7, 0.0, -2.0))  # pushed 1.7 m off the hover point (limit 1.5 m)
        if out.done:
            break
    assert out.done and out.reason.startswith("abort: 1.70 m from the hover point horizontally"), out.reason
    assert "during step_roll_1" in out.reason and out.body_rates is None and out.phase == "abort"
    assert task.windows[-1][0] == "step_roll_1" and math.isfinite(task.windows[-1][2])
    again = task.update(v.inp())  # stays ended
    assert again.done and again.reason == out.reason and again.body_rates is None


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"max_tilt": 0.1}, "abort: tilt"),  # the doublet tilts 0.5 rad/s x 0.3 s = 0.15 rad
        ({"max_rate": 0.3}, "abort: roll rate +0.50 rad/s beyond the limit 0.3 rad/s"),
    ],
)
def test_abort_when_the_first_step_trips_a_limit(kw, msg):
    task = _task(**kw)
    v = _Vehicle()
    out = v.fly(task, 30.0)
    assert out.done and out.reason.startswith(msg), out.reason
    assert "during step_roll_1" in out.reason
    assert "step_pitch_1" not in _phases(v.log)


def test_abort_when_the_vertical_limit_is_exceeded():
    task = _task()
    v = _Vehicle()
    for _ in range(int(30 / DT)):
        out = task.update(v.inp())
        v.t += DT
        if out.phase == "return_roll_1":
            v.position = np.array((0.0, 0.0, -2.6))
        if out.done:
            break
    assert out.reason == "abort: 0.60 m above the hover point, beyond 0.5 m during return_roll_1"


def test_refused_when_the_hover_is_not_steady():
    task = _task(settle_timeout=3.0)
    v = _Vehicle()
    out = v.fly(task, 30.0, wobble=0.1)  # rolls ±0.1 rad at 1 Hz: reaches the point but never steady
    assert out.done and out.reason.startswith("abort: refused: not in a steady hover within settle_timeout 3 s")
    assert not any(ph.startswith("step_") for _, ph, _ in v.log)
    assert all(r is None for _, _, r in v.log)
    t_settle = next(t for t, ph, _ in v.log if ph == "settle")
    assert v.log[-1][0] - t_settle == pytest.approx(3.0, abs=0.01)


def test_refused_when_the_hover_point_is_never_reached():
    task = _task(reach_timeout=5.0)
    v = _Vehicle()
    v.position = np.array((3.0, 0.0, -2.0))  # held 3 m away (the synthetic vehicle does not move)
    out = v.fly(task, 10.0)
    assert out.done and "abort: refused: not in a steady hover: the hover point was not reached" in out.reason
    assert v.log[-1][0] == pytest.approx(5.0, abs=0.01)


def test_not_steady_again_after_a_step_aborts():
    task = _task(settle_timeout=2.0)
    v = _Vehicle()
    out = None
    t_ret = None
    for _ in range(int(40 / DT)):
        out = task.update(v.inp())
        v.t += DT
        if out.phase == "return_roll_1":
            t_ret = v.t if t_ret is None else t_ret
            v.euler[0] = 0.12 * math.sin(math.pi * (v.t - t_ret))  # keeps rocking (tilt above settle_tilt)
        if out.done:
            break
    assert out.reason.startswith("abort: not steady again within 2 s in return_roll_1 (seen ")


# ---------------------------------------------------------------------------------------------------- config
def _ns(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    cfgmod.add_config_arguments(p)
    return p.parse_args(list(argv))


def test_task_identify_reads_the_identify_table():
    c = cfgmod.build_config(_ns("--task", "identify"))
    assert c.task.kind == "identify" and c.task.identify == IdentifyParams()
    assert "identify" in cfgmod.TASKS
    doc = tomllib.loads(cfgmod.to_toml(c))
    assert doc["identify"]["amplitude"] == [0.5, 0.5, 0.4] and doc["task"]["kind"] == "identify"


def test_task_identify_needs_rate_output():
    with pytest.raises(ParameterError, match="--task identify flies body-rate steps and needs --output rates"):
        cfgmod.build_config(_ns("--task", "identify", "--output", "actuator"))


def test_identify_table_errors_name_the_file_and_key(tmp_path):
    f = tmp_path / "id.toml"
    f.write_text('[task]\nkind = "identify"\n[identify]\namplitude = [0.5, 0.5, 0.4]\nspeed = 3\n')
    with pytest.raises(ParameterError, match=r"id.toml \[identify\]: unknown key\(s\) speed"):
        cfgmod.build_config(_ns("--task", "identify", "--task-file", str(f)))
    f.write_text('[task]\nkind = "identify"\n[identify]\nrepeats = 0\n')
    with pytest.raises(ParameterError, match=r"repeats must be an integer in 1\.\.10"):
        cfgmod.build_config(_ns("--task-file", str(f)))
    f.write_text('[task]\nkind = "identify"\n[identify]\nrepeats = 1\nshape = "step"\n')
    c = cfgmod.build_config(_ns("--task-file", str(f)))
    assert c.task.identify.repeats == 1 and c.task.identify.shape == "step"
