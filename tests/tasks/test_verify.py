"""The verification task on its own: its parameters' validation, its sizing, and its sequence against a simple
closed loop of the desired body (η follows η* through N η̈ + K̄_R η̇ + K_P (η − η*) = 0; u along thrust)."""

from __future__ import annotations

import math

import pytest

from offboard.physics.params import ParameterError
from offboard.tasks.base import TaskInput
from offboard.tasks.hover import HoverTask
from offboard.tasks.position_loop import PositionGains, PositionLoop
from offboard.tasks.verify import VerifyParams, VerifyTask, thrust_step, window_phase


def make_task(params: VerifyParams | None = None, md: float = 1.0, kt: float = 2.0,
              max_tilt: float = 0.45) -> VerifyTask:
    loop = PositionLoop(1.0, 9.81, 1.0 * kt / md, 20.0, PositionGains(max_tilt=max_tilt))
    return VerifyTask(HoverTask(loop, 0.0, 2.0, target=(0.0, 0.0, -2.0), yaw=0.0), params)


@pytest.mark.parametrize(("kw", "msg"), [
    ({"repeats": 0}, "repeats"), ({"axes": ("roll", "roll")}, "axes"), ({"axes": ("tilt",)}, "axes"),
    ({"amplitude": (0.1, 0.1)}, "amplitude"), ({"amplitude": (0.1, 0.1, 0.9)}, "amplitude"),
    ({"min_window": math.nan}, "min_window"), ({"window_timeout": 1.0}, "window_timeout"),
    ({"axes": (), "thrust_pairs": 0}, "nothing to verify"), ({"thrust_fraction": 0.0}, "thrust_fraction"),
])
def test_bad_parameters_say_what_to_change(kw, msg):
    with pytest.raises(ParameterError, match=msg):
        VerifyParams(**kw)


def test_sizing_stays_inside_the_limits():
    """Roll/pitch steps are tilt_fraction of --max-tilt; Δz within the thrust margins and the travel bound."""
    t = make_task(max_tilt=0.2)
    assert t.amplitudes[0] == pytest.approx(0.3 * 0.2) and t.amplitudes[2] == pytest.approx(0.3)
    assert t.tau_t == pytest.approx(0.5)  # m_d / k̄_T
    assert t.thrust_len == pytest.approx(3.0)
    p = VerifyParams()
    dz = thrust_step(1.0, 9.81, 20.0, 0.5, 3.0, p)
    assert dz == t.dz
    assert dz * 0.5 / 1.0 * (3.0 - 0.5) <= p.max_travel + 1e-12  # the climb of one window
    assert thrust_step(1.0, 9.81, 10.5, 0.05, 1.0, p) == pytest.approx(0.5 * (10.5 - 9.81))  # the thrust margin


def _fly(task: VerifyTask, n: float = 1.0, kp: float = 16.0, kr: float = 8.0, t_end: float = 400.0):
    """Close the loop on a toy vehicle: attitude per axis as the desired body, position as a point mass whose
    thrust is z_ρ along the tilted axis, velocity damped as k̄_T/m_d along thrust. Returns (phases, last output)."""
    dt = 0.004
    eta = [0.0, 0.0, 0.0]
    deta = [0.0, 0.0, 0.0]
    pos = [0.0, 0.0, -2.0]
    vel = [0.0, 0.0, 0.0]
    phases: list[str] = []
    t = 0.0
    out = None
    while t < t_end:
        inp = TaskInput(t, tuple(pos), tuple(vel), tuple(eta), rates=tuple(deta), landed=False)
        out = task.update(inp)
        if not phases or phases[-1] != out.phase:
            phases.append(out.phase)
        if out.done:
            break
        for i in range(3):
            acc = (-kr * deta[i] - kp * (eta[i] - out.attitude[i])) / n
            deta[i] += acc * dt
            eta[i] += deta[i] * dt
        # thrust axis (small angles): x'' = -g θ, y'' = g φ, z'' = g - z_ρ/m + damping along thrust
        zr = out.z[0]
        acc = [-zr * math.sin(eta[1]), zr * math.sin(eta[0]), 9.81 - zr - 2.0 * vel[2]]
        for i in range(3):
            vel[i] += acc[i] * dt
            pos[i] += vel[i] * dt
        t += dt
    return phases, out


def test_the_sequence_of_windows_and_its_end():
    """Every planned window is flown in order, both directions per axis, and the task ends "complete"."""
    task = make_task(VerifyParams(repeats=1, thrust_pairs=1))
    phases, out = _fly(task)
    assert out is not None and out.done and out.reason == "complete", (out, phases[-5:])
    windows = [p for p in phases if p.startswith("verify_") and p.split("_")[-1].isdigit()]
    assert windows == [window_phase(a, k) for a in ("roll", "pitch", "yaw") for k in range(1, 5)] + \
        [window_phase("thrust", 1), window_phase("thrust", 2)]
    assert phases[-1] == "verify_done"
    assert [w[0] for w in task.windows] == windows


def test_a_window_that_never_settles_aborts_and_says_so():
    """A body far slower than the window timeout allows: "abort: verify: … never settled"."""
    task = make_task(VerifyParams(repeats=1, thrust_pairs=0, window_timeout=3.0, min_window=0.5))
    _, out = _fly(task, n=50.0, kp=16.0, kr=60.0)
    assert out is not None and out.done
    assert out.reason.startswith("abort: verify: verify_roll_1") and "never settled" in out.reason


def test_heading_is_fixed_once_the_steps_begin():
    task = make_task(VerifyParams(repeats=1, thrust_pairs=0, axes=("roll",)))
    assert task.set_heading(0.3) == ""
    _fly(task, t_end=20.0)
    assert "fixed" in task.set_heading(0.1)


def test_settling_time_of_the_second_order():
    """5 % settling of η̈ = −a₁ η̇ − a₀ (η − 1): critical damping a₀ = 1, a₁ = 2 settles when (1 + t) e^(−t) = 0.05,
    t = 4.744 s; an underdamped body when its envelope stays inside."""
    from offboard.tasks.verify import settling_time

    assert settling_time(1.0, 2.0) == pytest.approx(4.744, abs=0.01)
    assert settling_time(16.0, 8.0) == pytest.approx(4.744 / 4.0, abs=0.01)  # the same shape, 4 × faster
    assert settling_time(0.0, 1.0) == math.inf


def test_fixed_windows_last_their_length():
    """With ``window`` given (as offboard verify sets it from the desired body) every rotational window lasts
    exactly its axis's length (4 ms cycles), not until the settle rule holds."""
    task = make_task(VerifyParams(repeats=1, thrust_pairs=0, axes=("roll", "yaw"), window=(2.0, 2.0, 3.0)))
    _, out = _fly(task)
    assert out is not None and out.done and out.reason == "complete"
    lengths = {ph: b - a for ph, a, b in task.windows}
    assert all(abs(v - 2.0) < 0.01 for k, v in lengths.items() if "roll" in k)
    assert all(abs(v - 3.0) < 0.01 for k, v in lengths.items() if "yaw" in k)
    with pytest.raises(ParameterError, match="window"):
        VerifyParams(window=(0.1, 1.0, 1.0))
