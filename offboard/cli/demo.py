"""``offboard demo`` (the README's ``make demo``): the paper's experiments, then a real flight against the emulator.

1. The paper's four experiments in the simulator (``offboard scenario fig3|fig4|fig6|fig7``): figures and metrics.
2. The emulator (``python -m sim``, PX4 personality, a flat ceiling 1.5 m above home) on loopback, and the app
   as its own process exactly as on a companion computer: ``offboard fly --task hover --arm`` takes off and holds,
   then ``offboard fly --task slide --wrench sensor`` (from the air) touches the ceiling with the tool tip, pushes
   and slides in +x, then leaves to Hold.
3. ``offboard plot`` of both flights' CSV and .tlog.

This is a CLI entry, not library code: it dispatches to the simulator package :mod:`sim`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from offboard.cli.args import RawHelpFormatter, plain
from offboard.config.paths import config_dir

SCENARIOS = ("fig3", "fig4", "fig6", "fig7")
ROOT = Path(__file__).resolve().parents[2]
WORLD = config_dir() / "emulator" / "ceiling_flat.toml"
IDEAL_VEHICLE = ("--vehicle", str(config_dir() / "vehicles" / "quad_x_ideal.toml"))  # matches the ideal rate loop
# lockstep from boot; a wait lasts up to 3 s of wall time (a loaded machine deschedules the app for over 1 s)
LOCKSTEP_EMULATOR = ("--lockstep-at-boot", "--lockstep-timeout", "3")
LOCKSTEP_APP = ("--lockstep", "--link-silence", "0.5")  # answer every ATTITUDE; a lockstep vehicle pauses with us
READY = "EMULATOR READY "


def _run_scenarios(out: Path) -> list[str]:
    scenarios = importlib.import_module("sim.scenarios")
    failed = []
    for name in SCENARIOS:
        print(f"== scenario {name}", flush=True)
        if scenarios.main([name, "--out", str(out)]):
            failed.append(f"scenario {name}")
    return failed


def _start_emulator(speedup: float, world: Path, signing_key: str | None = None) -> tuple[subprocess.Popen[str], dict]:
    # the paper's contact task (Sec. V): the emulator's clean world, not its realistic default (docs/realworld.md);
    # in lockstep (docs/lockstep.md), paced at ``speedup``: the flights do not depend on the machine's load (free
    # running, a busy machine's scheduling delays, scaled by the speedup, reach the stiff contact's damping)
    cmd = [sys.executable, "-m", "sim", "--ideal", "--api", "udpin://127.0.0.1:0", "--gcs", "none", "--speedup",
           str(speedup), "--world", str(world), *LOCKSTEP_EMULATOR]
    if signing_key is not None:  # PX4 signs from its main branch on (1.13 and 1.15 have no signing)
        cmd += ["--signing-key", signing_key, "--px4-version", "main"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    for line in proc.stdout:  # blocks until the emulator prints its ready line (or exits)
        if line.startswith(READY):
            return proc, json.loads(line[len(READY):])
    proc.wait()
    raise RuntimeError(f"the emulator exited with code {proc.returncode} before it was ready")


def _fly(url: str, name: str, out: Path, extra: Sequence[str], signing_key: str | None = None) -> tuple[int, dict]:
    log_dir = out / name
    summary = log_dir / "summary.json"
    cmd = [sys.executable, "-m", "offboard.cli", "fly", "--connect", url, "--arm", "--log-dir", str(log_dir),
           "--summary-json", str(summary), *LOCKSTEP_APP, *extra,
           *(("--signing-key", signing_key) if signing_key is not None else ())]
    print(f"== flight {name}: offboard fly {' '.join(cmd[4:])}", flush=True)
    rc = subprocess.run(cmd, cwd=ROOT, check=False).returncode
    doc = json.loads(summary.read_text()) if summary.exists() else {}
    return rc, doc


def _plot(log_dir: Path) -> int:
    csvs = sorted(log_dir.glob("*.csv"))
    if not csvs:
        print(f"no CSV in {log_dir}", file=sys.stderr)
        return 1
    return importlib.import_module("offboard.records.plot").main([str(csvs[-1])])


def _flights(out: Path, speedup: float, signing_key: str | None = None) -> list[str]:
    failed = []
    proc, ready = _start_emulator(speedup, WORLD, signing_key)
    url = f"udpout://127.0.0.1:{ready['api_local_port']}"
    try:
        flights = (
            ("hover", ["--task", "hover", "--altitude", "1.0", "--duration", "10", *IDEAL_VEHICLE]),
            ("slide", ["--task", "slide", "--wrench", "sensor", *IDEAL_VEHICLE,
                       "--desired", str(config_dir() / "desired" / "slide.toml")]),
        )
        for name, extra in flights:
            t0 = time.monotonic()
            rc, doc = _fly(url, name, out, extra, signing_key)
            keys = ("exit_reason", "position_error_max_m", "position_error_rms_m", "yaw_error_max_deg",
                    "loop_rate_hz_vehicle", "missed_cycles", "latency_ms_p99", "contact_time_s", "slide_length_m",
                    "max_slide_speed_mps", "signing")
            brief = {k: round(doc[k], 4) if isinstance(doc[k], float) else doc[k]
                     for k in keys if doc.get(k) is not None}
            print(f"   {name}: exit code {rc}, {time.monotonic() - t0:.1f} s wall, {json.dumps(brief)}", flush=True)
            if rc != 0:
                failed.append(f"flight {name}")
            elif _plot(out / name):
                failed.append(f"plot {name}")
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return failed


def parser() -> argparse.ArgumentParser:
    """The options of ``offboard demo``."""
    p = argparse.ArgumentParser(allow_abbrev=False, prog="offboard demo", description=plain(__doc__),
                                formatter_class=RawHelpFormatter)
    p.add_argument("--out", default="out/demo", help="folder for figures, logs and summaries (default out/demo)")
    p.add_argument("--speedup", type=float, default=2.0,
                   help="emulator time / wall time for the flights (default 2; 1 is real time)")
    p.add_argument("--no-flights", action="store_true", help="only the paper's experiments in the simulator")
    p.add_argument("--no-scenarios", action="store_true", help="only the flights against the emulator")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="fly signed: MAVLink 2 signing in the emulator (PX4 main) and the app with this key file "
                   "(mode 0600; docs/signing.md; default: none, unsigned)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo into ``--out`` (default ``out/demo``); returns 0 when every part succeeded."""
    p = parser()
    args = p.parse_args(list(argv) if argv is not None else None)
    if not 0.1 <= args.speedup <= 20.0:
        p.error(f"--speedup must be between 0.1 and 20, got {args.speedup}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failed = [] if args.no_scenarios else _run_scenarios(out)
    if not args.no_flights:
        failed += _flights(out, args.speedup, args.signing_key)
    print(f"demo output in {out.resolve()}" + (f"; FAILED: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
