"""``python bench/torque.py``: the torque and motor paths (issue 21) on the realistic emulated PX4 main, 5 seeds.

For each seed, against its own emulator in lockstep (``python -m sim --autopilot px4 --px4-version main --zenoh
ENDPOINT --seed S``: its default realistic PX4-like world, its PX4 a zenoh client of the app's router):

* hover 20 s on ``--output torque`` and on ``--output motors``: position error against the estimate and the truth;
* η* steps (config/tasks/step.toml) with N = 0.3, 1, 3 I, K_P = diag(16, 16, 4), K̄_R = 2√K_P on ``--output torque
  --motor-lead 100``: the 10–90 % roll rise on the truth against the desired-body model;
* the slide against the flat ceiling with ``--wrench sensor`` on ``--output torque``.

Prints one JSON line per flight and writes docs/torque-figures.md (``--out``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from tests.e2e.harness import ZENOH_PX4, Truth, fly_subprocess, start_vehicle, zenoh_endpoint  # noqa: E402
from tests.e2e.test_steps import STEPS, measured_rise_time, model_rise_time  # noqa: E402

INERTIAS = (0.3, 1.0, 3.0)
KP = (16.0, 16.0, 4.0)
KR = tuple(2.0 * math.sqrt(k) for k in KP)


async def _fly(seed: int, d: Path, output: str, args: list[str], world: tuple[str, ...] = (),
               truth_rate: str = "250") -> tuple[int, dict[str, Any], Truth]:
    ep = zenoh_endpoint()
    async with start_vehicle(*ZENOH_PX4, "--zenoh", ep, "--seed", str(seed), "--truth-rate", truth_rate,
                             *world) as emu:
        truth = await Truth.open(emu.truth_url)
        code, s, _ = await fly_subprocess(["--connect", emu.api_url, "--truth", emu.truth_url, "--arm", "--output",
                                           output, "--zenoh", ep, *args], d)
        truth.close()
    return code, s, truth


async def hover(seed: int, d: Path, output: str) -> dict[str, Any]:
    code, s, _ = await _fly(seed, d, output, ["--task", "hover", "--duration", "20"], truth_rate="50")
    return {"code": code, "reason": s.get("exit_reason"), "est_max": s.get("position_error_max_m"),
            "est_rms": s.get("position_error_rms_m"), "truth_max": s.get("truth_error_max_m"),
            "truth_rms": s.get("truth_error_rms_m"), "missed": s.get("missed_cycles")}


async def step(seed: int, d: Path, n: float) -> dict[str, Any]:
    args = ["--task", "step", "--desired-inertia", f"{n},{n},{n}", "--stiffness", ",".join(map(str, KP)),
            "--damping-rot", ",".join(f"{k:.6g}" for k in KR), "--motor-lead", "100"]
    code, s, truth = await _fly(seed, d, "torque", args)
    out: dict[str, Any] = {"code": code, "reason": s.get("exit_reason"), "n": n}
    if code == 0:
        t0 = next(t for t, phase in s["phases"] if phase == "step")
        t = np.array([x.t for x in truth.samples])
        eul = np.array([truth.euler(x) for x in truth.samples])
        (t_roll, d_roll), *_ = STEPS
        out["rise"] = measured_rise_time(t, eul[:, 0], t0 + t_roll, d_roll[0], target=d_roll[0])
        out["model"] = model_rise_time(n, KR[0], KP[0])
        pre = eul[(t < t0 + t_roll) & (t > t0 + t_roll - 0.3), 0]
        out["pre_roll"] = float(np.mean(pre)) if pre.size else None
    return out


async def slide(seed: int, d: Path) -> dict[str, Any]:
    code, s, _ = await _fly(seed, d, "torque", ["--task", "slide", "--wrench", "sensor", "--desired",
                                                "config/desired/slide.toml"],
                            ("--world", "tests/e2e/worlds/ceiling.toml"), truth_rate="50")
    return {"code": code, "reason": s.get("exit_reason"), "slide_m": s.get("slide_length_m"),
            "max_speed": s.get("max_slide_speed_mps")}


def _f(v: Any, f: str = ".3f") -> str:
    return "–" if v is None else format(v, f)


def _write(path: Path, rows: list[dict[str, Any]], seeds: list[int], wall: float) -> None:
    lines = ["# The torque and motor paths on the realistic emulated PX4 main (issue 21)", "",
             f"Written by `python bench/torque.py` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} ("
             f"{wall / 60:.1f} min of wall time), seeds {', '.join(map(str, seeds))}: each flight against its own "
             "emulator (`--autopilot px4 --px4-version main --zenoh`, the realistic PX4-like world), lockstep.", ""]
    hov = [r for r in rows if r["kind"] == "hover"]
    lines += ["## Hover 20 s", "", "| seed | output | exit | estimate max / rms [m] | truth max / rms [m] | missed |",
              "|---|---|---|---|---|---|"]
    for r in hov:
        lines.append(f"| {r['seed']} | {r['output']} | {r['code']} {r['reason']} | {_f(r['est_max'])} / "
                     f"{_f(r['est_rms'])} | {_f(r['truth_max'])} / {_f(r['truth_rms'])} | {r['missed']} |")
    st = [r for r in rows if r["kind"] == "step"]
    lines += ["", "## η* steps, --output torque --motor-lead 100 (roll 10–90 % rise on the truth)", "",
              "| seed | N / I | exit | pre-step roll [rad] | rise [s] | model [s] | error |",
              "|---|---|---|---|---|---|---|"]
    for r in st:
        err = f"{100 * (r['rise'] / r['model'] - 1):+.1f} %" if r.get("rise") else "–"
        lines.append(f"| {r['seed']} | {r['n']:g} | {r['code']} {r['reason']} | {_f(r.get('pre_roll'))} | "
                     f"{_f(r.get('rise'))} | {_f(r.get('model'))} | {err} |")
    for n in INERTIAS:
        errs = [r["rise"] / r["model"] - 1 for r in st if r["n"] == n and r.get("rise")]
        if errs:
            big, med = 100 * max(abs(e) for e in errs), 100 * statistics.median(abs(e) for e in errs)
            lines.append(f"\nN = {n:g} I: |error| largest {big:.1f} %, median {med:.1f} %, mean "
                         f"{100 * statistics.mean(errs):+.1f} %")
    sl = [r for r in rows if r["kind"] == "slide"]
    lines += ["", "## Slide, --wrench sensor --output torque", "", "| seed | exit | slid [m] | max speed [m/s] |",
              "|---|---|---|---|"]
    for r in sl:
        lines.append(f"| {r['seed']} | {r['code']} {r['reason']} | {_f(r['slide_m'])} | {_f(r['max_speed'])} |")
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


async def main_async(a: argparse.Namespace) -> int:
    seeds = list(range(1, a.seeds + 1))
    work = Path(tempfile.mkdtemp(prefix="torque-"))
    rows: list[dict[str, Any]] = []
    t0 = time.time()
    jobs: list[tuple[dict[str, Any], Any]] = []  # (what the row says, a coroutine factory taking the flight's dir)
    for seed in seeds:
        if "hover" in a.tasks:
            for o in ("torque", "motors"):
                jobs.append(({"kind": "hover", "seed": seed, "output": o}, lambda d, s=seed, o=o: hover(s, d, o)))
        if "step" in a.tasks:
            for n in INERTIAS:
                jobs.append(({"kind": "step", "seed": seed}, lambda d, s=seed, n=n: step(s, d, n)))
        if "slide" in a.tasks:
            jobs.append(({"kind": "slide", "seed": seed}, lambda d, s=seed: slide(s, d)))
    sem = asyncio.Semaphore(a.jobs)

    async def run(i: int, head: dict[str, Any], fn: Any) -> None:
        async with sem:
            d = work / f"f{i}"
            d.mkdir()
            r = {**head, **await fn(d)}
            rows.append(r)
            print(json.dumps(r), flush=True)

    await asyncio.gather(*(run(i, head, fn) for i, (head, fn) in enumerate(jobs)))
    rows.sort(key=lambda r: (r["kind"], r["seed"], r.get("output", ""), r.get("n", 0)))
    _write(Path(a.out), rows, seeds, time.time() - t0)
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2, help="flights at once")
    p.add_argument("--tasks", nargs="+", default=["hover", "step", "slide"], choices=["hover", "step", "slide"])
    p.add_argument("--out", default=str(ROOT / "docs" / "torque-figures.md"))
    return asyncio.run(main_async(p.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
