"""``make sitl``: the app flown against a real PX4 SITL build, and the emulator's PX4 on the same flights.

A real PX4 (a SITL build with the SIH quad and the ``zenoh`` module) is named by ``PX4_SITL=<dir>``: the folder
holds a ``px4`` script that starts it (``<dir>/px4 start [--zenoh] [--instance I]``, ``<dir>/px4 stop``), its
MAVLink offboard link on udp 127.0.0.1:14540 and, with ``--zenoh``, its zenoh-pico client connecting to a router
on tcp/127.0.0.1:7447 (the app). Without ``PX4_SITL`` this prints why and exits 0: the project passes its tests
on a machine without PX4, and ``make test`` never runs this.

Flights, each from a fresh PX4 boot (PX4's zenoh client never reconnects to a new router), per output path
(``--output torque`` and ``--output rates``): a hover of 8 s, then ``offboard verify`` with K_P = diag(16, 16, 4),
K̄_R = 2√K_P and N = 0.3 / 1 / 3 I: the achieved N̂ and K̂_R per axis with their 95 % intervals, fitted over many
η* steps (one step's rise time on a GPS-aided estimate is too noisy a measure: the same flight gave −22 % and +3 %
in two runs here). The same flights then run against the emulator's PX4 (``--px4-version main``, its realistic
world of this airframe, config/realworld/px4_sih.toml, lockstep, its Zenoh side for the torque path), so that the
two stand side by side. Writes ``docs/sitl-figures.md`` (``--out``) and prints each line. Exit 1 when a real-PX4
torque flight misses its bound (hover within 1 m of the hold point; N̂ roll and pitch within 5 % of N)."""

from __future__ import annotations

import argparse
import asyncio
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


from tests.e2e.harness import ZENOH_PX4, fly_subprocess, start_vehicle, zenoh_endpoint  # noqa: E402

KP = (16.0, 16.0, 4.0)
KR = tuple(2.0 * math.sqrt(k) for k in KP)
INERTIAS = (0.3, 1.0, 3.0)
VEHICLE = "config/vehicles/px4_sih_quad.toml"
# the emulator's side of the comparison: the same airframe in the world of PX4 main's SIH (its own yaw rate loop)
EMULATOR_WORLD = ("--real-world", "config/realworld/px4_sih.toml")
RATIO_BOUND = 0.05  # the torque path's acceptance: N̂ roll and pitch within 5 % of the desired N
HOVER_BOUND_M = 1.0  # largest distance from the hold point of a GPS-aided SITL hover (as the rates path)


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
    ep = zenoh_endpoint()
    zen = ["--zenoh", ep] if output in ("torque", "motors") else []
    async with start_vehicle(*ZENOH_PX4, "--vehicle", VEHICLE, *EMULATOR_WORLD, "--seed", str(seed), *zen) as emu:
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--arm", "--output", output, "--vehicle", VEHICLE, *zen, *extra], d,
            timeout=240.0)
    return {"code": code, "summary": summary, "err": err[-3000:]}


async def verify_flight(connect: list[str], output: str, n: float, d: Path) -> dict[str, Any]:
    """``offboard verify`` with N = n I (K_P, K̄_R as the steps'): its JSON report."""
    from tests.e2e.harness import lockstep_app_args

    argv = [*lockstep_app_args(["--connect", *connect]), "--arm", "--output", output, "--vehicle", VEHICLE,
            "--desired-inertia", f"{n},{n},{n}", "--stiffness", ",".join(map(str, KP)),
            "--damping-rot", ",".join(f"{k:.6g}" for k in KR), "--json", "--log-dir", str(d), "--no-status",
            "--out", str(d)]
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "offboard.cli", "verify", *argv, cwd=str(ROOT),
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 600.0)
    doc = json.loads(out) if out.strip() else {}
    q = {x["name"]: x for x in doc.get("quantities", [])}
    r: dict[str, Any] = {"code": proc.returncode, "reason": doc.get("verdict") or err.decode()[-300:]}
    for name in ("N_roll", "N_pitch", "N_yaw", "K_R_roll", "K_R_pitch", "K_R_yaw"):
        if name in q:
            r[name] = (q[name]["ratio"], *q[name]["ratio_interval"])
    return r


def figures(res: dict[str, Any], n: float | None) -> dict[str, Any]:
    s = res["summary"]
    out: dict[str, Any] = {"code": res["code"], "reason": s.get("exit_reason"),
                           "pos_max": s.get("position_error_max_m"), "pos_rms": s.get("position_error_rms_m"),
                           "loop_hz": s.get("loop_rate_hz_vehicle"), "lat_p50": s.get("latency_ms_p50")}
    if res["code"] != 0:
        out["stderr"] = res["err"][-600:]
    return out


def _f(v: Any, f: str = ".3f") -> str:
    return "–" if v is None else format(v, f)


async def main_async(a: argparse.Namespace) -> int:
    folder = os.environ.get("PX4_SITL")
    if not folder and "real" in a.where:
        print("make sitl: no PX4 given: set PX4_SITL=<folder with a 'px4' start script> (a PX4 SITL build with the "
              "SIH quad and the zenoh module); nothing flown")
        return 0
    px4 = RealPx4(Path(folder)) if folder else None
    work = Path(tempfile.mkdtemp(prefix="sitl-"))
    rows: list[dict[str, Any]] = []
    t_start = time.time()
    for output in a.outputs:
        for where in a.where:
            for n in ((() if a.no_hover else (None,)) + tuple(a.inertias)):
                d = work / f"{where}-{output}-{n}"
                d.mkdir()
                if n is None:
                    extra = ["--task", "hover", "--duration", "8", "--altitude", "2"]
                    res = await (fly_real(px4, output, extra, d) if where == "real" else
                                 fly_emulated(output, extra, d, a.seed))
                    row = {"where": where, "output": output, "n": n, **figures(res, n)}
                else:
                    row = {"where": where, "output": output, "n": n,
                           **(await _verify(px4, where, output, n, d, a.seed))}
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "stderr"}), flush=True)
                if row.get("stderr"):
                    print(row["stderr"], file=sys.stderr)
    wall = time.time() - t_start
    _write(Path(a.out), rows, wall)
    bad = [r for r in rows if r["where"] == "real" and r["output"] == "torque" and (
        (r["n"] is None and (r["code"] != 0 or (r["pos_max"] or 9.0) > HOVER_BOUND_M))
        or (r["n"] is not None and not all(k in r and abs(r[k][0] - 1.0) <= RATIO_BOUND
                                           for k in ("N_roll", "N_pitch"))))]
    for r in bad:
        what = "hover" if r["n"] is None else f"N = {r['n']:g} I"
        print(f"make sitl: real PX4, --output torque, {what}: out of bounds ({r.get('reason')})")
    return 1 if bad else 0


async def _verify(px4: RealPx4 | None, where: str, output: str, n: float, d: Path, seed: int) -> dict[str, Any]:
    if where == "real":
        assert px4 is not None
        px4.start(zenoh=output in ("torque", "motors"))
        try:
            return await verify_flight(["udpin://127.0.0.1:14540"], output, n, d)
        finally:
            px4.stop()
    ep = zenoh_endpoint()
    zen = ["--zenoh", ep] if output in ("torque", "motors") else []
    async with start_vehicle(*ZENOH_PX4, "--vehicle", VEHICLE, *EMULATOR_WORLD, "--seed", str(seed), *zen) as emu:
        return await verify_flight([emu.api_url, *zen], output, n, d)


def _ratio(r: dict[str, Any], key: str) -> str:
    v = r.get(key)
    return "–" if v is None else f"{v[0]:.3f} [{v[1]:.2f}, {v[2]:.2f}]"


def _write(path: Path, rows: list[dict[str, Any]], wall: float) -> None:
    lines = ["# The app against a real PX4 SITL build and against the emulator's PX4", "",
             f"Written by `make sitl` (bench/sitl.py) on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
             f"{wall / 60:.1f} min of wall time. Vehicle file {VEHICLE}. Real PX4: main 02e73e3b SITL, SIH quad X, "
             "zenoh module, restarted for each flight, real time. Emulator: `--autopilot px4 --px4-version main`, "
             f"its realistic world for this airframe (`{EMULATOR_WORLD[1]}`), lockstep, with its Zenoh side for the "
             "torque path.", "",
             "## Hover 8 s", "", "| output | vehicle | exit | position max / rms [m] (estimate) | loop [Hz] | "
             "latency p50 [ms] |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["n"] is None:
            lines.append(f"| {r['output']} | {'real PX4' if r['where'] == 'real' else 'emulator'} | {r['code']} "
                         f"{r.get('reason') or ''} | {_f(r['pos_max'])} / {_f(r['pos_rms'])} | "
                         f"{_f(r['loop_hz'], '.0f')} | {_f(r['lat_p50'], '.2f')} |")
    lines += ["", "## The achieved body: `offboard verify`, N = n I, K_P = diag(16, 16, 4), K̄_R = 2√K_P", "",
              "Achieved / desired ratio with its 95 % interval (output-error fit over the step windows, jackknife; "
              "docs/verify.md). N̂ is in the gauge of the configured K_P.", "",
              "| output | vehicle | N / I | exit | N̂ roll | N̂ pitch | N̂ yaw | K̂_R roll | K̂_R pitch |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["n"] is not None:
            lines.append(f"| {r['output']} | {'real PX4' if r['where'] == 'real' else 'emulator'} | {r['n']:g} | "
                         f"{r['code']} | {_ratio(r, 'N_roll')} | {_ratio(r, 'N_pitch')} | {_ratio(r, 'N_yaw')} | "
                         f"{_ratio(r, 'K_R_roll')} | {_ratio(r, 'K_R_pitch')} |")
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
