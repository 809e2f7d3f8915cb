"""``make sitl``: the app flown against a real PX4 SITL build, and the emulator's PX4 on the same flights.

A real PX4 (a SITL build with the SIH quad and the ``zenoh`` module) is named by ``PX4_SITL=<dir>``: the folder
holds a ``px4`` script that starts it (``<dir>/px4 start [--zenoh] [--instance I]``, ``<dir>/px4 stop``), its
MAVLink offboard link on udp 127.0.0.1:14540 and, with ``--zenoh``, its zenoh-pico client connecting to a router
on tcp/127.0.0.1:7447 (the app). Without ``PX4_SITL`` this prints why and exits 0: the project passes its tests
on a machine without PX4, and ``make test`` never runs this.

Flights, each from a fresh PX4 boot (PX4's zenoh client never reconnects to a new router), per output path
(``--output torque`` and ``--output rates``): a hover, then the η* steps of config/tasks/step.toml with K_P =
diag(16, 16, 4), K̄_R = 2√K_P and N = 0.3 / 1 / 3 I. The roll step's 10–90 % rise time is read from the app's
CSV (PX4's own attitude estimate: SIH's EKF2 on a simulated IMU) against the desired-body model
N η̈ + K̄_R η̇ + K_P (η − η*) = 0. The same flights then run against the emulator's PX4 personality
(``--px4-version main``, the realistic world, lockstep, its Zenoh side for ``--output torque``), read the same
way, so that the two stand side by side. Writes ``docs/sitl-figures.md`` (``--out``) and prints each line.
Exit 1 when a real-PX4 torque flight misses its bound (hover within 1 m of the hold point, each rise within 5 %).
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from tests.e2e.harness import fly_subprocess, start_vehicle  # noqa: E402
from tests.e2e.test_steps import STEPS, measured_rise_time, model_rise_time  # noqa: E402

KP = (16.0, 16.0, 4.0)
KR = tuple(2.0 * math.sqrt(k) for k in KP)
INERTIAS = (0.3, 1.0, 3.0)
VEHICLE = "config/vehicles/px4_sih_quad.toml"
RISE_BOUND = 0.05  # the torque path's acceptance: every roll rise within 5 % of the model
HOVER_BOUND_M = 1.0  # largest distance from the hold point of a GPS-aided SITL hover (as the rates path)


def step_args(n: float) -> list[str]:
    return ["--task", "step", "--desired-inertia", f"{n},{n},{n}", "--stiffness", ",".join(map(str, KP)),
            "--damping-rot", ",".join(f"{k:.6g}" for k in KR)]


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, np.ndarray] = {}
    for k in ("t", "roll", "att_roll"):
        out[k] = np.array([float(r[k]) if r[k] not in ("", "nan") else math.nan for r in rows])
    out["phase"] = np.array([r["phase"] for r in rows])
    return out


def roll_rise(csv_path: Path, summary: dict[str, Any]) -> float | None:
    """The first roll step's 10–90 % rise [s] on the app's own estimate (the CSV), from the step's start to its
    target η*."""
    d = read_csv(csv_path)
    phases = summary.get("phases") or []
    t0 = next((t for t, p in phases if p == "step"), None)
    if t0 is None:
        return None
    (t_roll, d_roll), *_ = STEPS
    t, roll, target = d["t"], d["roll"], d["att_roll"]
    at = np.searchsorted(t, t0 + t_roll + 0.05)
    if at >= t.size:
        return None
    try:
        return measured_rise_time(t, roll, t0 + t_roll, d_roll[0], target=float(target[at]))
    except AssertionError:
        return None


class RealPx4:
    """The real PX4 of ``PX4_SITL``: started fresh for each flight, stopped after."""

    def __init__(self, folder: Path) -> None:
        self.script = folder / "px4"
        if not self.script.exists():
            raise SystemExit(f"PX4_SITL={folder}: no 'px4' start script there")

    def start(self, zenoh: bool) -> None:
        args = [str(self.script), "start"] + (["--zenoh"] if zenoh else [])
        r = subprocess.run(args, capture_output=True, text=True, timeout=60)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(args)} failed: {r.stderr.strip() or r.stdout.strip()}")

    def stop(self) -> None:
        subprocess.run([str(self.script), "stop"], capture_output=True, text=True, timeout=60)


async def fly_real(px4: RealPx4, output: str, extra: list[str], d: Path) -> dict[str, Any]:
    px4.start(zenoh=output == "torque")
    try:
        code, summary, err = await fly_subprocess(
            ["--connect", "udpin://127.0.0.1:14540", "--arm", "--output", output, "--vehicle", VEHICLE, *extra], d,
            timeout=240.0)
    finally:
        px4.stop()
    return {"code": code, "summary": summary, "err": err[-3000:]}


async def fly_emulated(output: str, extra: list[str], d: Path, seed: int) -> dict[str, Any]:
    emu_args = ["--autopilot", "px4", "--px4-version", "main", "--vehicle", VEHICLE, "--seed", str(seed)]
    async with start_vehicle(*emu_args, zenoh=output == "torque") as emu:
        zen = ["--zenoh", emu.zenoh_endpoint] if output == "torque" else []
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--arm", "--output", output, "--vehicle", VEHICLE, *zen, *extra], d,
            timeout=240.0)
    return {"code": code, "summary": summary, "err": err[-3000:]}


def figures(res: dict[str, Any], n: float | None) -> dict[str, Any]:
    s = res["summary"]
    out: dict[str, Any] = {"code": res["code"], "reason": s.get("exit_reason"),
                           "pos_max": s.get("position_error_max_m"), "pos_rms": s.get("position_error_rms_m"),
                           "loop_hz": s.get("loop_rate_hz_vehicle"), "lat_p50": s.get("latency_ms_p50")}
    if n is not None and s.get("csv"):
        rise = roll_rise(Path(s["csv"]), s)
        out["rise"] = rise
        out["model"] = model_rise_time(n, KR[0], KP[0])
        out["err"] = rise / out["model"] - 1 if rise else None
    if res["code"] != 0:
        out["stderr"] = res["err"][-600:]
    return out


def _f(v: Any, f: str = ".3f") -> str:
    return "–" if v is None else format(v, f)


async def main_async(a: argparse.Namespace) -> int:
    folder = os.environ.get("PX4_SITL")
    if not folder:
        print("make sitl: no PX4 given: set PX4_SITL=<folder with a 'px4' start script> (a PX4 SITL build with the "
              "SIH quad and the zenoh module); nothing flown")
        return 0
    px4 = RealPx4(Path(folder))
    work = Path(tempfile.mkdtemp(prefix="sitl-"))
    rows: list[dict[str, Any]] = []
    t_start = time.time()
    for output in a.outputs:
        for where in a.where:
            for n in ((() if a.no_hover else (None,)) + tuple(a.inertias)):
                d = work / f"{where}-{output}-{n}"
                d.mkdir()
                extra = (["--task", "hover", "--duration", "8", "--altitude", "2"] if n is None else step_args(n))
                if where == "real":
                    res = await fly_real(px4, output, extra, d)
                else:
                    res = await fly_emulated(output, extra, d, a.seed)
                row = {"where": where, "output": output, "n": n, **figures(res, n)}
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "stderr"}), flush=True)
                if row.get("stderr"):
                    print(row["stderr"], file=sys.stderr)
    wall = time.time() - t_start
    _write(Path(a.out), rows, wall)
    bad = [r for r in rows if r["where"] == "real" and r["output"] == "torque" and (
        r["code"] != 0 or (r["n"] is None and (r["pos_max"] or 9.0) > HOVER_BOUND_M)
        or (r["n"] is not None and (r.get("err") is None or abs(r["err"]) > RISE_BOUND)))]
    for r in bad:
        what = "hover" if r["n"] is None else f"N = {r['n']:g} I"
        print(f"make sitl: real PX4, --output torque, {what}: out of bounds ({r.get('reason')}, rise error "
              f"{_f(r.get('err'), '+.3f')})")
    return 1 if bad else 0


def _write(path: Path, rows: list[dict[str, Any]], wall: float) -> None:
    lines = ["# The app against a real PX4 SITL build and against the emulator's PX4", "",
             f"Written by `make sitl` (bench/sitl.py) on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
             f"{wall / 60:.1f} min of wall time. Vehicle file {VEHICLE}; K_P = diag(16, 16, 4), K̄_R = 2√K_P; "
             "roll 10–90 % rise of the first η* step (0.15 rad) on the app's own estimate (CSV), against the "
             "desired-body model. Real PX4: main 02e73e3b SITL, SIH quad X, zenoh module, restarted for each "
             "flight. Emulator: `--autopilot px4 --px4-version main`, realistic world, lockstep.", "",
             "| output | vehicle | flight | exit | hover max / rms [m] | roll rise [s] | model [s] | error | "
             "loop [Hz] | latency p50 [ms] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        flight = "hover 8 s" if r["n"] is None else f"steps N = {r['n']:g} I"
        lines.append(f"| {r['output']} | {'real PX4' if r['where'] == 'real' else 'emulator'} | {flight} | "
                     f"{r['code']} {r.get('reason') or ''} | {_f(r['pos_max'])} / {_f(r['pos_rms'])} | "
                     f"{_f(r.get('rise'))} | {_f(r.get('model'))} | "
                     f"{_f(100 * r['err'], '+.1f') + ' %' if r.get('err') is not None else '–'} | "
                     f"{_f(r['loop_hz'], '.0f')} | {_f(r['lat_p50'], '.2f')} |")
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--outputs", nargs="+", default=["torque", "rates"], choices=["torque", "rates"])
    p.add_argument("--where", nargs="+", default=["real", "emulator"], choices=["real", "emulator"])
    p.add_argument("--inertias", nargs="+", type=float, default=list(INERTIAS))
    p.add_argument("--no-hover", action="store_true", help="the step flights only")
    p.add_argument("--seed", type=int, default=1, help="the emulator's seed")
    p.add_argument("--out", default=str(ROOT / "docs" / "sitl-figures.md"))
    return asyncio.run(main_async(p.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
