"""``offboard verify``'s acceptance (issue 22), flown against the emulator in lockstep: the figures of docs/verify.md.

Parts (``--parts``, default all):

* ``ideal``: the clean world (``--ideal``, quad_x_ideal.toml), K_P = diag(16, 16, 4), K̄_R = (8, 8, 4),
  N = 0.3 / 1 / 3 I paired with m_d = 0.5 / 1 / 2 kg (k̄_T = 2 m_d: the same 2 1/s thrust-axis pole), at 250 Hz and
  at 1 kHz (``--rate 1000 --position-hz 250``); the N = I flight flown twice to compare the reports bit for bit.
* ``misconfig``: N = I, m_d = 1 kg flown with a vehicle file whose inertia is 1.3 × the emulator's (J 30 % off),
  on the actuator path (PX4 1.13, where J turns the law's ω̇ into a torque: N̂ should move to N/1.3) and on the
  rates path (where J cancels out of ω_sp = ω + T_r J⁻¹τ̄: N̂ should not move), beside the correct file.
* ``realworld``: the realistic world of each personality (PX4-like rates, PX4 1.13 actuator, ArduPilot-like
  rates), seeds 1–5, N = I, m_d = 1 kg: each report's ratios and intervals, and the fit of the emulator's truth
  read with the record's own latency (record.truth_latency) — "the value the truth implies" — and whether each
  interval contains it.
* ``twin`` (with ``realworld``): beside every realistic flight its *exact-estimate twin* — the same world, seed and
  flight with the estimate's random error switched off (the personality's realistic-world file with ``wander``,
  ``fix_noise``, ``attitude_noise`` and ``rate_noise`` zeroed; latency, fusion lag, telemetry jitter and the rate
  loop kept). The twin's report is the body the vehicle becomes when nothing random is in the estimate: a reference
  for the noisy flight's interval that is not itself a noisy fit (the truth's fit carries the estimate's error
  through the law's loop, docs/verify.md). ``twin_contained``: whether each interval contains the twin's ratio.

Each flight is ``offboard verify --json`` as a user runs it, its own emulator (``python -m sim``, lockstep,
``--truth-rate 250``); ``--jobs`` flights at once. Prints one JSON line per flight and a summary, writes every
result into ``--out`` (JSON). Usage: ``python bench/verify.py [--parts ideal,misconfig,realworld] [--seeds 5]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from offboard.cli.verify import _config, _parser, verify_csv  # noqa: E402
from offboard.flight.assembly import motor_lead_params  # noqa: E402
from offboard.verification.analysis import verify  # noqa: E402
from offboard.verification.fit import ThrustPlant  # noqa: E402
from offboard.verification.record import load_csv, truth_latency, with_truth  # noqa: E402
from tests.e2e.harness import ZENOH_PX4, Truth, lockstep_app_args, start_vehicle, zenoh_endpoint  # noqa: E402
from tests.prefork import spawn_module  # noqa: E402

KP = "16,16,4"
KR = "8,8,4"
IDEAL_VEHICLE = "config/vehicles/quad_x_ideal.toml"


def desired(n: float, md: float) -> list[str]:
    return ["--desired-inertia", f"{n},{n},{n}", "--stiffness", KP, "--damping-rot", KR, "--desired-mass", f"{md}",
            "--damping-thrust", f"{2.0 * md}"]


ZENOH = "@zenoh"  # in a case's emulator and app args: this flight's own Zenoh endpoint (tests/e2e/harness.py)


async def flight(name: str, out: Path, emu_args: list[str], app_args: list[str]) -> dict[str, Any]:
    """One ``offboard verify`` flight; its report, the truth-implied figures and their containment. The truth is
    kept beside the CSV (``truth.npz``: t [s], ZYX Euler [rad], NED velocity [m/s]) for ``--refit``."""
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ep = zenoh_endpoint()
    emu_args = [ep if a == ZENOH else a for a in emu_args]
    app_args = [ep if a == ZENOH else a for a in app_args]
    async with start_vehicle(*emu_args, "--truth-rate", "250") as emu:
        truth = await Truth.open(emu.truth_url)
        argv = lockstep_app_args(["--connect", emu.api_url, *app_args])
        proc = await spawn_module("offboard.cli", ["verify", *argv, "--arm", "--log-dir", str(d), "--no-status",
                                                   "--json"], cwd=ROOT)
        stdout, stderr = await proc.communicate()
        truth.close()
    res: dict[str, Any] = {"name": name, "code": proc.returncode, "wall_s": round(time.time() - t0, 1),
                           "app_args": app_args}
    csvs = sorted(d.glob("*.csv"))
    res["csv"] = str(csvs[-1]) if csvs else None
    if res["csv"] and truth.samples:
        np.savez_compressed(d / "truth.npz", t=np.array([s.t for s in truth.samples]),
                            euler=np.array([Truth.euler(s) for s in truth.samples]),
                            velocity=np.array([s.velocity for s in truth.samples]))
        res["truth_file"] = str(d / "truth.npz")
    try:
        rep = json.loads(stdout)
    except json.JSONDecodeError:
        res["error"] = stderr.decode()[-1500:]
        return res
    _results(res, rep)
    return res


def _results(res: dict[str, Any], rep: dict[str, Any]) -> None:
    """Fill ``res`` from a report and, with a truth file, the truth-implied figures."""
    res["report"] = {q["name"]: {"ratio": q["ratio"], "interval": q["ratio_interval"]} for q in rep["quantities"]}
    res["problems"] = rep["problems"]
    res["exit"] = rep["exit_code"]
    res["loop"] = rep.get("loop")
    res["raw"] = rep
    tf = res.get("truth_file")
    if not (rep.get("csv") and tf and Path(tf).is_file()):
        return
    ns = _parser().parse_args([a for a in res["app_args"] if a != "--lockstep"])
    cfg = _config(ns)
    af = cfg.airframe
    record = load_csv(rep["csv"])
    tr = np.load(tf)
    t, eul, vel = tr["t"], tr["euler"], tr["velocity"]
    lat = truth_latency(record, t, eul, vel)
    v = verify(with_truth(record, t, eul, vel, lat), cfg.desired, af.mass,
               ThrustPlant(af.drag[2] / af.mass, af.motor_time_constant, af.gravity), lead=motor_lead_params(cfg))
    res["truth_latency_s"] = lat
    res["truth"] = {q.name: q.ratio for q in v.quantities}
    res["truth_problems"] = v.problems
    res["contained"] = {k: bool(r["interval"][0] <= res["truth"][k] <= r["interval"][1])
                        for k, r in res["report"].items() if k in res["truth"]}
    # The truth-implied value is a fit too, on the truth, which carries the estimate's error through the law's
    # loop (the law held the estimate, not the truth, on η*): its own interval beside the report's, and whether
    # the two agree (|difference| within the root sum of squares of the half-widths).
    res["truth_interval"] = {q.name: q.ratio_interval for q in v.quantities}
    res["agree"] = {}
    for k, r in res["report"].items():
        if k in res["truth"]:
            hw_e = 0.5 * (r["interval"][1] - r["interval"][0])
            lo, hi = res["truth_interval"][k]
            res["agree"][k] = bool(abs(r["ratio"] - res["truth"][k]) <= float(np.hypot(hw_e, 0.5 * (hi - lo))))


def refit(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The flights of an earlier run (their CSVs and truth files) fitted again with this code."""
    out = []
    for r in results:
        r = {k: v for k, v in r.items() if k not in ("report", "truth", "contained", "raw", "truth_interval",
                                                     "agree")}
        if not r.get("csv") or not Path(r["csv"]).is_file():
            out.append(r)
            continue
        ns = _parser().parse_args([*[a for a in r["app_args"] if a != "--lockstep"], "--from-csv", r["csv"]])
        v = verify_csv(r["csv"], _config(ns), ns.tolerance)
        rep = v.as_dict()
        rep["csv"] = r["csv"]
        _results(r, rep)
        out.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "raw"}, default=str), flush=True)
    return out


def misconfigured_vehicle(src: Path, factor: float, dst: Path) -> Path:
    """A copy of the vehicle file ``src`` with its inertia × ``factor`` (the [body] inertia line only)."""
    text = src.read_text()
    data = tomllib.loads(text)
    inertia = data["body"]["inertia"]
    start = text.index("inertia = [[")
    end = text.index("]]", start) + 2
    rows = ",\n           ".join("[" + ", ".join(f"{factor * x:.6g}" for x in row) + "]" for row in inertia)
    dst.write_text(text[:start] + f"inertia = [{rows}]" + text[end:])
    return dst


TORQUE_APP = ["--output", "torque", "--zenoh", ZENOH, "--motor-lead", "100"]

RANDOM_ESTIMATE_ERROR = ("wander", "fix_noise", "attitude_noise", "rate_noise")
"""The [estimate] keys of a realistic-world file that are random draws (zeroed in the twin's file)."""


def exact_estimate_world(autopilot: str, dst: Path) -> Path:
    """The realistic world of ``autopilot`` (config/realworld/<autopilot>.toml) with the estimate's random error
    zeroed (:data:`RANDOM_ESTIMATE_ERROR`), written to ``dst``; every deterministic delay and the rate loop kept."""
    import tomli_w

    data = tomllib.loads((ROOT / "config" / "realworld" / f"{autopilot}.toml").read_text())
    est = data["estimate"]
    for k in RANDOM_ESTIMATE_ERROR:
        if k in est:
            est[k] = [0.0] * len(est[k]) if isinstance(est[k], list) else 0.0
    data["name"] = f"{data.get('name', autopilot)}-exact-estimate"
    dst.write_text(tomli_w.dumps(data))
    return dst


def cases(parts: list[str], seeds: int, work: Path, short: bool = False, real_windows: tuple[int, int] = (2, 4),
          ) -> list[tuple[str, list[str], list[str]]]:
    """(name, emulator args, app args) of every flight of ``parts``; ``real_windows``: (--repeats, --thrust-pairs)
    of the realistic flights; with ``twin`` in ``parts`` each realistic flight's exact-estimate twin
    (``twin-…``) too."""
    out: list[tuple[str, list[str], list[str]]] = []
    brief = ["--repeats", "1", "--thrust-pairs", "2"] if short else []
    if "ideal" in parts:
        for rate in (250, 1000):
            fast = ["--rate", "1000", "--position-hz", "250"] if rate == 1000 else []
            for n, md in ((0.3, 0.5), (1.0, 1.0), (3.0, 2.0)):
                out.append((f"ideal-{rate}-N{n}-m{md}", ["--ideal"], ["--vehicle", IDEAL_VEHICLE, *desired(n, md),
                                                                     *fast]))
        out.append(("ideal-250-N1.0-m1.0-again", ["--ideal"], ["--vehicle", IDEAL_VEHICLE, *desired(1.0, 1.0)]))
    if "torque" in parts:  # the ideal world's PX4 main over Zenoh: no rate loop between the law and the mixer
        for n, md in ((0.3, 0.5), (1.0, 1.0), (3.0, 2.0)):
            out.append((f"ideal-torque-N{n}-m{md}", ["--ideal", *ZENOH_PX4, "--zenoh", ZENOH],
                        ["--vehicle", IDEAL_VEHICLE, *desired(n, md), *TORQUE_APP]))
    if "misconfig" in parts:
        wrong = misconfigured_vehicle(ROOT / IDEAL_VEHICLE, 1.3, work / "quad_x_ideal_J130.toml")
        act = ["--px4-version", "1.13"]
        for tag, emu, out_args in (("actuator", ["--ideal", *act], ["--output", "actuator"]),
                                   ("rates", ["--ideal"], [])):
            for vtag, veh in (("right", ROOT / IDEAL_VEHICLE), ("J130", wrong)):
                out.append((f"misconfig-{tag}-{vtag}", emu, ["--vehicle", str(veh), *desired(1.0, 1.0), *out_args,
                                                             *brief]))
    if "realworld" in parts:
        rw = brief or ["--repeats", str(real_windows[0]), "--thrust-pairs", str(real_windows[1])]
        for tag, emu, app in (("px4-rates", ["--autopilot", "px4"], []),
                              ("px4-actuator", ["--autopilot", "px4", "--px4-version", "1.13"],
                               ["--output", "actuator"]),
                              ("px4main-torque", [*ZENOH_PX4, "--zenoh", ZENOH], TORQUE_APP),
                              ("ardupilot-rates", ["--autopilot", "ardupilot"], ["--set-guid-options"])):
            autopilot = "ardupilot" if "ardupilot" in emu else "px4"
            exact = ["--real-world", str(exact_estimate_world(autopilot, work / f"{autopilot}-exact-estimate.toml"))]
            for seed in range(1, seeds + 1):
                out.append((f"real-{tag}-s{seed}", [*emu, "--seed", str(seed)], [*desired(1.0, 1.0), *app, *rw]))
                if "twin" in parts:
                    out.append((f"twin-{tag}-s{seed}", [*emu, *exact, "--seed", str(seed)],
                                [*desired(1.0, 1.0), *app, *rw]))
    return out


NAMES = ("N_roll", "N_pitch", "N_yaw", "K_R_roll", "K_R_pitch", "K_R_yaw", "m_d", "m_thrust")


def table(results: list[dict[str, Any]]) -> str:
    """Markdown: one row per flight, each ratio with its interval, the truth's ratio and whether it is inside."""
    head = "| flight | exit | " + " | ".join(NAMES) + " | truth inside |"
    lines = [head, "|" + "---|" * (len(NAMES) + 3)]
    for r in sorted(results, key=lambda r: r["name"]):
        rep = r.get("report")
        if not rep:
            lines.append(f"| {r['name']} | {r.get('code')} | " + " | ".join("–" for _ in NAMES) +
                         f" | {r.get('problems') or r.get('error', '')} |")
            continue
        cells = []
        for n in NAMES:
            q = rep.get(n)
            if q is None:
                cells.append("–")
                continue
            c = f"{q['ratio']:.3f} [{q['interval'][0]:.3f}, {q['interval'][1]:.3f}]"
            if "truth" in r and n in r["truth"]:
                c += f" (truth {r['truth'][n]:.3f}{'' if r['contained'][n] else ' **out**'})"
            cells.append(c)
        inside, total = sum(r.get("contained", {}).values()), len(r.get("contained", {}))
        code = r.get("exit", r.get("code"))
        lines.append(f"| {r['name']} | {code} | " + " | ".join(cells) + f" | {inside}/{total} |")
    return "\n".join(lines)


def with_twins(results: list[dict[str, Any]]) -> None:
    """Give every realistic flight whose twin flew ``twin`` (the twin's ratios) and ``twin_contained`` (whether each
    of its intervals contains the twin's ratio)."""
    by = {r["name"]: r for r in results}
    for r in results:
        tw = by.get("twin-" + r["name"][len("real-"):]) if r["name"].startswith("real-") else None
        if not (tw and tw.get("report") and r.get("report")):
            continue
        r["twin"] = {k: q["ratio"] for k, q in tw["report"].items()}
        r["twin_contained"] = {k: bool(q["interval"][0] <= r["twin"][k] <= q["interval"][1])
                               for k, q in r["report"].items() if k in r["twin"]}


def coverage(results: list[dict[str, Any]]) -> str:
    """Per path (the name less its seed): how many intervals contain the truth-implied value, rotation and thrust,
    and in how many the report and the truth's own fit agree within their intervals."""
    by: dict[str, list[int]] = {}
    twin: dict[str, list[int]] = {}
    for r in results:
        path = r["name"].rsplit("-s", 1)[0]
        c = by.setdefault(path, [0] * 6)
        for k, ok in r.get("twin_contained", {}).items():
            ct = twin.setdefault(path, [0] * 4)
            i = 2 if k.startswith("m_") else 0
            ct[i] += int(ok)
            ct[i + 1] += 1
        for k, ok in r.get("contained", {}).items():
            i = 2 if k.startswith("m_") else 0
            c[i] += int(ok)
            c[i + 1] += 1
            if not k.startswith("m_"):
                c[4] += int(r.get("agree", {}).get(k, False))
                c[5] += 1
    lines = [f"{p}: rotation {c[0]}/{c[1]}, thrust {c[2]}/{c[3]}; rotation agreeing with the truth's fit "
             f"{c[4]}/{c[5]}" for p, c in sorted(by.items())]
    lines += [f"{p}: containing the exact-estimate twin's ratio: rotation {c[0]}/{c[1]}, thrust {c[2]}/{c[3]}"
              for p, c in sorted(twin.items())]
    return "\n".join(lines)


async def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/verify.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--parts", default="ideal,misconfig,realworld")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--only", default="", help="run only the cases whose names contain one of these (comma-separated)")
    p.add_argument("--short", action="store_true", help="misconfig and realworld with --repeats 1 --thrust-pairs 2")
    p.add_argument("--out", default=str(ROOT / "out" / "verify" / "bench.json"))
    p.add_argument("--table", nargs="*", default=None, help="print the markdown table of result files, fly nothing")
    p.add_argument("--refit", nargs="*", default=None,
                   help="fit the flights of these result files again with this code (CSVs, truth), fly nothing")
    p.add_argument("--real-windows", default="2,4", help="--repeats,--thrust-pairs of the realistic flights")
    a = p.parse_args(argv)
    if a.table is not None:
        print(table([r for f in a.table for r in json.loads(Path(f).read_text())]))
        return 0
    if a.refit is not None:
        results = refit([r for f in a.refit for r in json.loads(Path(f).read_text())])
        with_twins(results)
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(results, indent=1, default=str))
        print(table(results))
        print(coverage(results))
        return 0
    work = Path(tempfile.mkdtemp(prefix="verify-bench-", dir=ROOT / "out" / "verify"))
    only = [x for x in a.only.split(",") if x] or [""]
    rw = tuple(int(x) for x in a.real_windows.split(","))
    todo = [c for c in cases(a.parts.split(","), a.seeds, work, a.short, rw) if any(o in c[0] for o in only)]
    sem = asyncio.Semaphore(a.jobs)
    results: list[dict[str, Any]] = []

    async def one(c: tuple[str, list[str], list[str]]) -> None:
        async with sem:
            try:
                r = await flight(c[0], work, c[1], c[2])
            except Exception as exc:  # a flight that could not run is a result too
                import traceback

                r = {"name": c[0], "error": repr(exc), "traceback": traceback.format_exc()[-2000:]}
            results.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "raw"}, default=str), flush=True)

    await asyncio.gather(*(one(c) for c in todo))
    by = {r["name"]: r for r in results}
    if "ideal-250-N1.0-m1.0" in by and "ideal-250-N1.0-m1.0-again" in by:
        q1 = by["ideal-250-N1.0-m1.0"].get("raw", {}).get("quantities")
        q2 = by["ideal-250-N1.0-m1.0-again"].get("raw", {}).get("quantities")
        print(f"ideal N = I twice: reports {'identical' if q1 == q2 and q1 is not None else 'DIFFERENT'}")
    with_twins(results)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(sorted(results, key=lambda r: r["name"]), indent=1, default=str))
    print(table(results))
    print(coverage(results))
    print(f"wrote {out} ({len(results)} flights, work in {work})")
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
