"""``python bench/torque.py``: the torque and motor paths (issue 21) on the realistic emulated PX4 main, 5 seeds.

For each seed, against its own emulator in lockstep (``python -m sim --autopilot px4 --px4-version main --zenoh
ENDPOINT --seed S``: its default realistic PX4-like world, its PX4 a zenoh client of the app's router):

* hover 20 s on ``--output torque`` and on ``--output motors``: position error against the estimate and the truth;
* η* steps (config/tasks/step.toml, from rest on the hover attitude) with N = 0.3, 1, 3 I, K_P = diag(16, 16, 4),
  K̄_R = 2√K_P on ``--output torque --motor-lead 100``: the 10–90 % roll rise on the truth against the desired-body
  model started from the truth's state at the step (and, to show what is left, with the estimate's attitude error);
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
from tests.e2e.test_steps import (  # noqa: E402
    STEPS,
    euler_rates,
    measured_rise_time,
    model_rise_time,
    model_rise_time_from,
)

INERTIAS = (0.3, 1.0, 3.0)
KP = (16.0, 16.0, 4.0)
KR = tuple(2.0 * math.sqrt(k) for k in KP)
FLIGHT_WALL_TIMEOUT = 1200.0  # s of wall time per flight: lockstep stretches on a loaded machine (one took > 300 s)


async def _fly(seed: int, d: Path, output: str, args: list[str], world: tuple[str, ...] = (),
               truth_rate: str = "250") -> tuple[int, dict[str, Any], Truth]:
    ep = zenoh_endpoint()
    async with start_vehicle(*ZENOH_PX4, "--zenoh", ep, "--seed", str(seed), "--truth-rate", truth_rate,
                             *world) as emu:
        truth = await Truth.open(emu.truth_url)
        code, s, _ = await fly_subprocess(["--connect", emu.api_url, "--truth", emu.truth_url, "--arm", "--output",
                                           output, "--zenoh", ep, *args], d, timeout=FLIGHT_WALL_TIMEOUT)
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
        deta = euler_rates(eul, np.array([x.rates for x in truth.samples]))
        (t_roll, d_roll), *_ = STEPS
        ts = t0 + t_roll
        i0 = int(np.argmax(t >= ts))
        out["rise"] = measured_rise_time(t, eul[:, 0], ts, d_roll[0], target=d_roll[0])
        out["model"] = model_rise_time(n, KR[0], KP[0])  # from rest
        out["model_state"] = model_rise_time_from(t, eul[:, 0], deta[:, 0], ts, d_roll[0], n, KR[0], KP[0],
                                                  target=d_roll[0])
        # the attitude the law was told: the app's estimate (its CSV) minus the truth, at the truth's samples
        log = np.genfromtxt(s["csv"], delimiter=",", names=True, usecols=("t", "roll"))
        e = np.interp(t, log["t"], log["roll"]) - eul[:, 0]
        out["model_est"] = model_rise_time_from(t, eul[:, 0], deta[:, 0], ts, d_roll[0], n, KR[0], KP[0],
                                                target=d_roll[0], offset=e)
        out["pre_roll"], out["pre_rate"], out["est_err"] = float(eul[i0, 0]), float(deta[i0, 0]), float(e[i0])
        out["settle_s"] = t0 - next((t for t, phase in s["phases"] if phase == "step_settle"), t0)
    return out


async def slide(seed: int, d: Path) -> dict[str, Any]:
    code, s, truth = await _fly(seed, d, "torque", ["--task", "slide", "--wrench", "sensor", "--desired",
                                                "config/desired/slide.toml"],
                            ("--world", "tests/e2e/worlds/ceiling.toml"), truth_rate="50")
    out = {"code": code, "reason": s.get("exit_reason"), "slide_m": s.get("slide_length_m"),
           "max_speed": s.get("max_slide_speed_mps")}
    phases = dict((ph, t) for t, ph in reversed(s.get("phases", [])))
    if "push" in phases:
        end = phases.get("release", phases.get("hold", math.inf))
        contact = [x for x in truth.samples if phases["push"] <= x.t < end]
        if contact:
            pitch = [truth.euler(x)[1] for x in contact]
            force = [x.contact_force_body[2] for x in contact if x.t >= phases["push"] + 0.2]  # past the impact
            out.update(truth_vx=max(x.velocity[0] for x in contact), pitch_min=min(pitch), pitch_max=max(pitch),
                       force_min=min(force, default=None), force_max=max(force, default=None))
    return out


def _f(v: Any, f: str = ".3f") -> str:
    return "–" if v is None else format(v, f)


TITLES = {"hover": "## Hover 20 s", "step": "## η* steps, --output torque --motor-lead 100 (roll 10–90 % rise on "
          "the truth)", "slide": "## Slide, --wrench sensor --output torque"}


def _sections(text: str) -> dict[str, list[str]]:
    """The ``## `` sections of a figures file written before, by title line (each with its lines up to the next)."""
    out: dict[str, list[str]] = {}
    cur: list[str] | None = None
    for line in text.splitlines():
        if line.startswith("## "):
            cur = out.setdefault(line, [])
        elif cur is not None:
            cur.append(line)
    return out


def _write(path: Path, rows: list[dict[str, Any]], seeds: list[int], wall: float, tasks: list[str]) -> None:
    """Write the figures file: the sections of ``tasks`` from ``rows``; the others kept from the file as it was."""
    when = (f"Flown on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, seeds {', '.join(map(str, seeds))} "
            f"(that run of `python bench/torque.py --tasks {' '.join(tasks)}`: {wall / 60:.1f} min of wall time).")
    old = _sections(path.read_text()) if path.exists() else {}
    lines = ["# The torque and motor paths on the realistic emulated PX4 main (issue 21)", "",
             "Written by `python bench/torque.py`: each flight against its own emulator (`--autopilot px4 "
             "--px4-version main --zenoh`, the realistic PX4-like world), lockstep. A run of some `--tasks` rewrites "
             "their sections and keeps the others; each section says when it was flown.", ""]

    def section(kind: str, body: list[str]) -> None:
        if kind in tasks:
            lines.extend([TITLES[kind], "", when, "", *body, ""])
        elif TITLES[kind] in old:
            lines.extend([TITLES[kind], *old[TITLES[kind]]])
            if lines[-1] != "":
                lines.append("")

    hov = [r for r in rows if r["kind"] == "hover"]
    body = ["| seed | output | exit | estimate max / rms [m] | truth max / rms [m] | missed |",
            "|---|---|---|---|---|---|"]
    for r in hov:
        body.append(f"| {r['seed']} | {r['output']} | {r['code']} {r['reason']} | {_f(r.get('est_max'))} / "
                     f"{_f(r.get('est_rms'))} | {_f(r.get('truth_max'))} / {_f(r.get('truth_rms'))} | "
                     f"{r.get('missed')} |")
    section("hover", body)
    st = [r for r in rows if r["kind"] == "step"]
    body = ["Each step comes once the body rests on the hover attitude (config/tasks/step.toml [step_settle]; "
              "*rest* is how long that took after the hover point). η₀, η̇₀: the truth's roll and roll rate at the "
              "step. The rise is read on the truth from its pre-step value to η*; the models' rises are read the "
              "same way: *from rest* N η̈ + K̄_R η̇ + K_P (η − η*) = 0 from η = η̇ = 0, *from the state* the same "
              "model started from the truth's η₀, η̇₀ (the acceptance: the vehicle moves as the desired body "
              "moves from where it is), *+ estimate* that model with the law's potential acting on the attitude "
              "the law was told (the app's estimate: η + e, e = estimate − truth, from the flight's CSV), which "
              "no controller can see.", "",
              "| seed | N / I | exit | rest [s] | η₀ [rad] | η̇₀ [rad/s] | rise [s] | from rest [s] | from the state "
              "[s] | error | + estimate [s] | error |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def err(r: dict[str, Any], key: str) -> str:
        return f"{100 * (r['rise'] / r[key] - 1):+.1f} %" if r.get("rise") and r.get(key) else "–"

    for r in st:
        body.append(f"| {r['seed']} | {r['n']:g} | {r['code']} {r['reason']} | {_f(r.get('settle_s'), '.2f')} | "
                     f"{_f(r.get('pre_roll'), '+.4f')} | {_f(r.get('pre_rate'), '+.4f')} | {_f(r.get('rise'))} | "
                     f"{_f(r.get('model'))} ({err(r, 'model')}) | {_f(r.get('model_state'))} | "
                     f"**{err(r, 'model_state')}** | {_f(r.get('model_est'))} | {err(r, 'model_est')} |")
    for key, what in (("model_state", "against the model from the state at the step"),
                      ("model_est", "against that model with the estimate's attitude error")):
        body.append("")
        for n in INERTIAS:
            errs = [r["rise"] / r[key] - 1 for r in st if r["n"] == n and r.get("rise")]
            if errs:
                big, med = 100 * max(abs(e) for e in errs), 100 * statistics.median(abs(e) for e in errs)
                within = sum(abs(e) <= 0.05 for e in errs)
                body.append(f"N = {n:g} I, {what}: {within} of {len(errs)} within 5 %, |error| largest {big:.1f} "
                             f"%, median {med:.1f} %, mean {100 * statistics.mean(errs):+.1f} %  ")
    section("step", body)
    sl = [r for r in rows if r["kind"] == "slide"]
    body = ["config/tasks/slide.toml with its [slide_torque] (the values of this path). *max speed*: the x speed the "
            "task judges (the estimate's, low-passed 0.3 s; bound 0.5 m/s); the truth's largest x speed and pitch "
            "from the push to the release (or the abort), its normal force from 0.2 s after the push (past the "
            "impact).", "",
            "| seed | exit | slid [m] | max speed [m/s] | truth: max x speed [m/s] | pitch [rad] | normal force [N] |",
            "|---|---|---|---|---|---|---|"]
    for r in sl:
        body.append(f"| {r['seed']} | {r['code']} {r['reason']} | {_f(r.get('slide_m'))} | {_f(r.get('max_speed'))} | "
                    f"{_f(r.get('truth_vx'))} | {_f(r.get('pitch_min'), '+.3f')}..{_f(r.get('pitch_max'), '+.3f')} | "
                    f"{_f(r.get('force_min'), '.2f')}..{_f(r.get('force_max'), '.2f')} |")
    section("slide", body)
    path.write_text("\n".join(lines).rstrip("\n") + "\n")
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
                jobs.append(({"kind": "step", "seed": seed, "n": n}, lambda d, s=seed, n=n: step(s, d, n)))
        if "slide" in a.tasks:
            jobs.append(({"kind": "slide", "seed": seed}, lambda d, s=seed: slide(s, d)))
    sem = asyncio.Semaphore(a.jobs)

    async def run(i: int, head: dict[str, Any], fn: Any) -> None:
        async with sem:
            d = work / f"f{i}"
            d.mkdir()
            try:
                r = {**head, **await fn(d)}
            except Exception as exc:  # one flight's failure is a row, not the end of the run
                r = {**head, "code": None, "reason": f"bench: {type(exc).__name__} {exc}"}
            rows.append(r)
            print(json.dumps(r), flush=True)

    await asyncio.gather(*(run(i, head, fn) for i, (head, fn) in enumerate(jobs)))
    rows.sort(key=lambda r: (r["kind"], r["seed"], r.get("output", ""), r.get("n", 0)))
    _write(Path(a.out), rows, seeds, time.time() - t0, a.tasks)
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
