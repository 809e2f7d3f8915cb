"""Acceptance (issue 6): --task slide --wrench observer against the emulator's flat and rough ceilings, beside the
same slide flown with --wrench sensor (same seed, initial state and output mode), and the energy at the ports.

Penetration is the tool tip's depth [m] past the ceiling surface under it (flat: the plane; rough: the profile of
the world file at the tip's x), from the emulator's truth, in the emulator's own frame (the world file's heights
as they are, not shifted by the app's home, which sits 3.3 mm lower where the CoG rests on the ground), over the
slide and the stop (from the start of the slide to the release; the impact of the first contact, in the push
phase, is reported beside it). The observer's estimate is compared with the FT sensor moved to the CoG during
contact (the app's summary: force error [N] world, torque error [N m] body).

Energy (docs/observer.md): ∫P_ext dt over every 2 s window fully in contact, from the flight's CSV
(:mod:`offboard.records.energy`), must stay at or below the tolerance E_wall + E_profile + E_q + E_w derived there.
"""

from __future__ import annotations

import csv

import pytest

from offboard.records.energy import (
    ESTIMATE_COLUMNS,
    PortEnergy,
    check_tolerance,
    estimate_error_energy,
    port_energy_csv,
    read_columns,
)
from offboard.tasks.slide import tip_position
from sim.emulator.world import load_world
from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, PX4_HOLD, Truth, app_for, start_vehicle

pytestmark = pytest.mark.e2e
# Real time: the slide's first contact is an impact whose absorption depends on the loop's timing; at 2x on this
# shared 2-core machine under other work (load 4) the push phase ran past the slide-speed bound (0.88 m/s, observer,
# rough) or the app missed ATTITUDE for 50 ms of vehicle time, where at 1x the same load passed.
SEED = "7"
# Force residual at the default 10 rad/s, torque residual at 50 rad/s. With the torque at 10 rad/s too the estimate
# lags the impact of the contact by 1/K = 0.1 s, the contact torque (d x f, ~1 N m) pitches the vehicle nose down
# and the push phase runs past the slide-speed bound (measured: 0.95 m/s at 10 rad/s, 0.59 m/s at 20, bound 0.5);
# the force bandwidth does not matter for that (force 50 / torque 10: 0.95 m/s; force 10 / torque 50: completes).
TORQUE_BANDWIDTH = "50"
FLAT = ("tests/e2e/worlds/ceiling.toml", None)
ROUGH = ("tests/e2e/worlds/ceiling_rough.toml", "tests/e2e/worlds/slide_rough_task.toml")
# docs/observer.md, "Energy at the ports": the tolerance on ∫P_ext over 2 s in contact.
K_WALL = 2000.0  # N/m, both world files
E_QUADRATURE = 0.002  # J: measured |trapezoid - rectangle| <= 0.0007 J per window (0.0012 J, contact from the estimate)
# J, observer only: steady, normal-force error 0.4 N rms x normal speed 0.036 m/s rms x 2 s = 0.029 J; at the impact
# the lagging estimate misses the whole contact force, so its share there is the wall's energy exchange, at most
# F_max^2 / (2 k_wall) per compression and per rebound: 2 x 0.0076 J
E_ESTIMATE = 0.045


def _max_ft_force(csv_path: str) -> float:
    with open(csv_path, newline="") as fh:
        return max((float(r["ft_fz"]) for r in csv.DictReader(fh) if r["in_contact"] == "1" and r["ft_fz"]),
                   default=0.0)


def energy_tolerance(csv_path: str, profile_height: float, observer: bool) -> float:
    """E_wall + E_profile + E_q (+ E_w with the observer) [J]; see docs/observer.md."""
    f_max = _max_ft_force(csv_path)
    e_wall = f_max * f_max / (2.0 * K_WALL)  # elastic energy the wall can give back, at the largest normal force
    e_profile = f_max * profile_height  # work of the normal force as the surface rises under the tip (z-only law)
    return e_wall + e_profile + E_QUADRATURE + (E_ESTIMATE if observer else 0.0)


async def _slide(tmp_path, world_task, wrench, *extra):
    world, task_file = world_task
    ceiling = load_world(world).ceiling
    assert ceiling is not None
    task = ["--task-file", task_file] if task_file else []
    async with start_vehicle(*IDEAL, "--seed", SEED, "--world", world) as emu:  # the paper's contact: ideal world
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "slide", "--wrench", wrench, "--arm", *IDEAL_VEHICLE,
                       "--desired", "config/desired/slide.toml", *task, *extra], tmp_path / wrench)
        code = await app.run()
        truth.close()
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason == "task slide: complete", f"{wrench}: {app.stats.exit_reason}"
    phases = dict((ph, t) for t, ph in reversed(app.stats.extra["phases"]))  # first time of each phase
    p = app.cfg.task.slide

    def pens(a: str, b: str) -> tuple[list[float], list]:
        during = [s for s in truth.samples if phases[a] <= s.t < phases[b]]
        assert during
        out = []
        for s in during:
            tip = tip_position(s.position, truth.euler(s), p.tool_offset)
            out.append(-(tip[2] - ceiling(tip[0])))  # the emulator's frame: its world file's heights, as is
        return out, during

    slide, during = pens("slide", "release")  # the slid length counts from the first contact, as the task's
    push, pushed = pens("push", "slide")
    forces = [s.contact_force_body[2] for s in during]
    energy = port_energy_csv(app.stats.extra["csv"])
    return app, truth, {"max_pen": max(slide), "final_pen": slide[-1], "impact_pen": max(push),
                        "min_force": min(forces), "max_force": max(forces),
                        "slid": during[-1].position[0] - pushed[0].position[0], "energy": energy.as_dict(),
                        "_energy": energy}


def _check_energy(app, run: dict, profile_height: float, observer: bool) -> None:
    energy: PortEnergy = run["_energy"]
    tol = energy_tolerance(app.stats.extra["csv"], profile_height, observer)
    print(f"  port energy: {energy.as_dict()}, tolerance {tol:.4f} J")
    assert energy.windows > 100, energy
    assert energy.ext.quadrature_j <= E_QUADRATURE
    why = check_tolerance(energy, tol)
    assert why is None, why


async def _compare(tmp_path, world_task, profile_height: float) -> None:
    app_s, _, sensor = await _slide(tmp_path, world_task, "sensor")
    app_o, truth_o, obs = await _slide(tmp_path, world_task, "observer", "--observer-bandwidth-torque",
                                       TORQUE_BANDWIDTH)
    summary = app_o.stats.summary()
    ob = summary["observer"]
    print(f"sensor:   { {k: v for k, v in sensor.items() if k != '_energy'} }")
    print(f"observer: { {k: v for k, v in obs.items() if k != '_energy'} }")
    print(f"observer vs FT sensor in contact: {ob}; bias {summary.get('observer_bias')}")
    r_max = obs["max_pen"] / sensor["max_pen"]
    r_fin = obs["final_pen"] / sensor["final_pen"]
    print(f"penetration observer/sensor: max {r_max:.3f}, final {r_fin:.3f}, impact "
          f"{obs['impact_pen'] / sensor['impact_pen']:.3f}")
    assert ob["calibration"] == "done"
    assert ob["contact_samples_vs_sensor"] > 0
    # contact kept along the slide and the stop (true contact force on the tool > 0.3 N), as with the sensor
    assert obs["min_force"] > 0.3, f"contact lost: min force {obs['min_force']:.2f} N"
    length = app_o.cfg.task.slide.slide_length
    assert 0.8 * length <= obs["slid"] <= 1.3 * length
    assert obs["max_pen"] < 0.01
    # issue 6: max and final penetration within 20 % of the sensor's
    assert abs(r_max - 1.0) <= 0.2
    assert abs(r_fin - 1.0) <= 0.2
    assert truth_o.samples[-1].custom_mode == PX4_HOLD
    # issue 6: no energy generated at the interaction port during contact, with either wrench source
    _check_energy(app_s, sensor, profile_height, observer=False)
    _check_energy(app_o, obs, profile_height, observer=True)
    # the estimate's own share of ∫P_ext, (ŵ - w_FT)·q̇ over 2 s, stays within the allowance E_w made for it
    share = estimate_error_energy(read_columns(app_o.stats.extra["csv"], ("t", "in_contact", *ESTIMATE_COLUMNS)))
    print(f"  estimate's share of the port energy: {share}")
    assert share.windows > 100
    assert share.actual_j <= E_ESTIMATE, share


async def test_slide_with_observer_keeps_contact_like_the_sensor(tmp_path):
    await _compare(tmp_path, FLAT, 0.0)


async def test_rough_slide_with_observer_keeps_contact_like_the_sensor(tmp_path):
    """Over the 3 cm bulge and the 3 cm dent of tests/e2e/worlds/ceiling_rough.toml (paper Fig. 7's profile)."""
    ceiling = load_world(ROUGH[0]).ceiling
    # within one window (at most 0.5 m/s x 2 s = 1 m of travel) this profile rises by at most one amplitude
    await _compare(tmp_path, ROUGH, ceiling.amplitude)  # type: ignore[union-attr]
