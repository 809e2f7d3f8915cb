"""``make realworld``: the issue-12 acceptance on the realistic emulator, several seeds per personality.

For each personality (PX4-like estimate, ArduPilot-like estimate) and seed it flies, each against its own emulator
in lockstep (``python -m sim`` with its default realistic world, ``--seed``), the app as a user would:

* hover 20 s: position error against the estimate and against the truth, the estimate's spread and distance from
  the truth, the time from the first setpoint to the hover point;
* η* steps (``config/tasks/step.toml``) with N = 0.3, 1, 3 I, K_P = diag(16, 16, 4), K̄_R = 2√K_P: the 10–90 %
  roll rise time on the truth against the desired-body model;
* the slide against the flat ceiling (``tests/e2e/worlds/ceiling.toml``), the land (after a short hover), and
  ``offboard identify`` (its fitted dead time and lag against the realistic world's, config/realworld/).

It prints one line per flight and writes the tables into ``docs/realworld-figures.md`` (``--out``). Flights run one
after another (``--jobs`` at once): a lockstep flight's figures do not depend on the machine's load, its wall
time does. Usage: ``python bench/realworld.py [--seeds 5] [--autopilots px4,ardupilot] [--tasks ...]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from offboard.config.paths import config_dir  # noqa: E402
from sim.sensors import load_real_world  # noqa: E402
from tests.e2e.harness import Truth, fly_subprocess, lockstep_app_args, start_vehicle  # noqa: E402
from tests.e2e.test_steps import STEPS, measured_rise_time, model_rise_time  # noqa: E402

TASKS = ("hover", "step", "slide", "land", "identify")
INERTIAS = (0.3, 1.0, 3.0)
KP = (16.0, 16.0, 4.0)
KR = tuple(2.0 * math.sqrt(k) for k in KP)


def _ap_args(ap: str) -> list[str]:
    return ["--set-guid-options"] if ap == "ardupilot" else []


async def hover(ap: str, seed: int, d: Path) -> dict[str, Any]:
    async with start_vehicle("--autopilot", ap, "--seed", str(seed), "--truth-rate", "50") as emu:
        code, s, _ = await fly_subprocess(["--connect", emu.api_url, "--truth", emu.truth_url, "--task", "hover",
                                             "--arm", "--duration", "20", *_ap_args(ap)], d)
    phases = dict((p, t) for t, p in reversed(s.get("phases", [])))
    q = s.get("estimate_quality") or {}
    return {"code": code, "reason": s.get("exit_reason"), "est_max": s.get("position_error_max_m"),
            "est_rms": s.get("position_error_rms_m"), "truth_max": s.get("truth_error_max_m"),
            "truth_rms": s.get("truth_error_rms_m"),
            "reach_s": (phases["hold"] - phases["takeoff"]) if "hold" in phases and "takeoff" in phases else None,
            "spread_pos": q.get("position_std_m"), "spread_vel": q.get("velocity_std_m_s"),
            "est_truth_max": q.get("truth_distance_max_m"), "accuracy": s.get("autopilot_accuracy")}


async def step(ap: str, seed: int, d: Path, n: float) -> dict[str, Any]:
    args = ["--task", "step", "--arm", "--output", "rates", "--desired-inertia", f"{n},{n},{n}",
            "--stiffness", ",".join(map(str, KP)), "--damping-rot", ",".join(map(str, KR)), *_ap_args(ap)]
    async with start_vehicle("--autopilot", ap, "--seed", str(seed), "--truth-rate", "250") as emu:
        truth = await Truth.open(emu.truth_url)
        code, s, _ = await fly_subprocess(["--connect", emu.api_url, *args], d)
        truth.close()
    out: dict[str, Any] = {"code": code, "reason": s.get("exit_reason"), "n": n}
    if code == 0:
        t0 = next(t for t, phase in s["phases"] if phase == "step")
        t = np.array([x.t for x in truth.samples])
        eul = np.array([truth.euler(x) for x in truth.samples])
        (t_roll, d_roll), _, _, _ = STEPS
        out["rise"] = measured_rise_time(t, eul[:, 0], t0 + t_roll, d_roll[0], target=d_roll[0])
        out["model"] = model_rise_time(n, KR[0], KP[0])
    return out


async def slide(ap: str, seed: int, d: Path) -> dict[str, Any]:
    async with start_vehicle("--autopilot", ap, "--seed", str(seed), "--world", "tests/e2e/worlds/ceiling.toml") as emu:
        code, s, _ = await fly_subprocess(["--connect", emu.api_url, "--task", "slide", "--wrench", "sensor",
                                             "--arm", "--desired", "config/desired/slide.toml", *_ap_args(ap)], d)
    return {"code": code, "reason": s.get("exit_reason"), "slide_m": s.get("slide_length_m"),
            "contact_s": s.get("contact_time_s"), "max_speed": s.get("max_slide_speed_mps")}


async def land(ap: str, seed: int, d: Path) -> dict[str, Any]:
    async with start_vehicle("--autopilot", ap, "--seed", str(seed)) as emu:
        (d / "up").mkdir()
        await fly_subprocess(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "2",
                              "--exit-mode", "hold" if ap == "px4" else "brake", *_ap_args(ap)], d / "up")
        code, s, _ = await fly_subprocess(["--connect", emu.api_url, "--task", "land", *_ap_args(ap)], d)
    return {"code": code, "reason": s.get("exit_reason")}


async def identify(ap: str, seed: int, d: Path) -> dict[str, Any]:
    vehicle = d / "vehicle.toml"
    shutil.copy(ROOT / "config/vehicles/quad_x.toml", vehicle)
    async with start_vehicle("--autopilot", ap, "--seed", str(seed)) as emu:
        cmd = [sys.executable, "-m", "offboard.cli", "identify", *lockstep_app_args(["--connect", emu.api_url]),
               "--arm", "--vehicle", str(vehicle), "--write", "--json", "--log-dir", str(d), "--no-status",
               *_ap_args(ap)]
        proc = await asyncio.create_subprocess_exec(*cmd, cwd=str(ROOT), stdout=asyncio.subprocess.PIPE,
                                                    stderr=asyncio.subprocess.PIPE)
        out, _ = await asyncio.wait_for(proc.communicate(), 600.0)
    doc = json.loads(out) if out.strip() else {}
    r: dict[str, Any] = {"code": proc.returncode, "reason": (doc.get("flight") or {}).get("exit_reason"),
                         "written": doc.get("written") is not None}
    for a, f in (doc.get("rate_loop") or {}).items():
        r[a] = (f["delay_s"], f["time_constant_s"])
    return r


def _fmt(v: Any, f: str = ".3f") -> str:
    return "–" if v is None else format(v, f)


async def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/realworld.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--autopilots", default="px4,ardupilot")
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--out", default=str(ROOT / "docs" / "realworld-figures.md"))
    a = p.parse_args(argv)
    tasks = [t for t in a.tasks.split(",") if t]
    work = Path(tempfile.mkdtemp(prefix="realworld-"))
    results: dict[str, list[dict[str, Any]]] = {}
    t_start = time.time()
    for ap in a.autopilots.split(","):
        for seed in range(1, a.seeds + 1):
            for task in tasks:
                flights = [(task, None)] if task != "step" else [(task, n) for n in INERTIAS]
                for name, n in flights:
                    d = work / f"{ap}-{seed}-{name}-{n}"
                    d.mkdir()
                    t0 = time.time()
                    try:
                        r = await (step(ap, seed, d, n) if name == "step" else globals()[name](ap, seed, d))
                    except Exception as exc:  # a flight that could not run is a result too
                        r = {"code": None, "reason": f"error: {exc!r}"}
                    r.update(ap=ap, seed=seed, wall_s=round(time.time() - t0, 1))
                    results.setdefault(f"{ap}:{name}", []).append(r)
                    print(json.dumps(r, default=str), flush=True)
                    _write(Path(a.out), results, a, time.time() - t_start, partial=True)  # a long run shows progress
    _write(Path(a.out), results, a, time.time() - t_start)
    return 0


def _write(path: Path, results: dict[str, list[dict[str, Any]]], a: argparse.Namespace, wall: float,
           partial: bool = False) -> None:
    lines = ["# Realistic-world acceptance figures (`make realworld`)", "",
             *(["**Partial: the run was still going when this was written.**", ""] if partial else []),
             f"Written by `python bench/realworld.py --seeds {a.seeds} --autopilots {a.autopilots} --tasks {a.tasks}`"
             f" on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} ({wall / 60:.1f} min of wall time). "
             "Each flight against its own emulator in lockstep, default realistic world (config/realworld/), "
             "the app's default vehicle file (config/vehicles/quad_x.toml, with dead-time compensation). "
             "Method and sources: docs/realworld.md.", ""]
    for ap in a.autopilots.split(","):
        rw = load_real_world(config_dir() / "realworld" / f"{ap}.toml")
        lines += [f"## {ap}", ""]
        h = results.get(f"{ap}:hover", [])
        if h:
            lines += ["| seed | exit | vs estimate max / rms [m] | vs truth max / rms [m] | reach after take-off [s] | "
                      "estimate spread pos [m] | vel [m/s] | estimate–truth max [m] |",
                      "|---|---|---|---|---|---|---|---|"]
            for r in h:
                lines.append(f"| {r['seed']} | {r['code']} {r.get('reason')} | {_fmt(r.get('est_max'))} / "
                             f"{_fmt(r.get('est_rms'))} | {_fmt(r.get('truth_max'))} / {_fmt(r.get('truth_rms'))} | "
                             f"{_fmt(r.get('reach_s'), '.1f')} | {r.get('spread_pos')} | {r.get('spread_vel')} | "
                             f"{_fmt(r.get('est_truth_max'))} |")
            lines.append("")
        s = results.get(f"{ap}:step", [])
        if s:
            lines += ["| seed | N / I | exit | roll 10–90 % rise [s] | model [s] | error |",
                      "|---|---|---|---|---|---|"]
            for r in s:
                rise, model = r.get("rise"), r.get("model")
                err = f"{100 * (rise / model - 1):+.1f} %" if rise and model else "–"
                lines.append(f"| {r['seed']} | {r['n']:g} | {r['code']} {r.get('reason')} | {_fmt(rise)} | "
                             f"{_fmt(model)} | {err} |")
            errs = [abs(r["rise"] / r["model"] - 1) for r in s if r.get("rise")]
            if errs:
                lines += ["", f"Largest |error| {100 * max(errs):.1f} %, median "
                          f"{100 * statistics.median(errs):.1f} %."]
            lines.append("")
        for task in ("slide", "land"):
            rs = results.get(f"{ap}:{task}", [])
            if rs:
                lines += [f"{task}: " + "; ".join(f"seed {r['seed']}: {r['code']} {r.get('reason')}"
                                                  + (f" (slid {_fmt(r.get('slide_m'), '.2f')} m)" if task == "slide"
                                                     else "") for r in rs), ""]
        rs = results.get(f"{ap}:identify", [])
        if rs:
            lines += ["| seed | exit | roll d / T [s] | pitch d / T [s] | yaw d / T [s] | written |",
                      "|---|---|---|---|---|---|"]
            for r in rs:
                cells = [f"{_fmt(r[x][0])} / {_fmt(r[x][1])}" if x in r else "–" for x in ("roll", "pitch", "yaw")]
                lines.append(f"| {r['seed']} | {r['code']} {r.get('reason')} | " + " | ".join(cells)
                             + f" | {r.get('written')} |")
            lines += ["", f"The realistic world's own (end to end): dead time {list(rw.dead_time)} s, lag "
                      f"{list(rw.lag or ())} s.", ""]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if not partial:
        print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
