"""``offboard check``: everything that can be known before arming, in one report (:mod:`offboard.check`).

Examples::

    offboard check --connect udpin://0.0.0.0:14540                         # PX4 SITL / the emulator
    offboard check --connect serial:///dev/ttyAMA0:921600 --rate 500 --json
    offboard check --link config/links/companion_serial.toml --task slide --wrench sensor

It takes the options of ``offboard fly`` (the flight it is to check: its rate, streams, output, link, vehicle
file) and ``--window S``, the vehicle time over which rates, latency, loss and the estimate's spread are measured.
One line per check with its verdict (ok / warn / FAIL) and the fix; ``--json`` prints the report as JSON instead.
Nothing is armed or commanded: no setpoint, no mode change, no PARAM_SET. Exit codes: 0 ready (no FAIL), 2 not
ready (a FAIL, or a configuration offboard fly would refuse).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
from collections.abc import Sequence

from offboard.check.report import FAIL, CheckLine, CheckReport
from offboard.check.run import run_check
from offboard.cli.args import HelpFormatter
from offboard.config.fly import add_config_arguments, build_config
from offboard.physics.params import ParameterError

__all__ = ["main", "parser"]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(allow_abbrev=False,
        prog="offboard check", formatter_class=HelpFormatter,
        description="Check a vehicle and its link before a flight: autopilot, parameters, granted stream rates, "
                    "latency, loss, the estimate, the link budget. Nothing is armed or commanded.",
    )
    c = p.add_argument_group("check")
    c.add_argument("--window", type=float, default=3.0, metavar="S",
                   help="vehicle time [s] over which rates, latency, loss and spread are measured (default 3)")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    add_config_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``offboard check``; returns the exit code (0 ready, 2 not ready)."""
    ns = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if not (math.isfinite(ns.window) and 1.0 <= ns.window <= 60.0):
        print(f"offboard check: --window must be in [1, 60] s, got {ns.window}", file=sys.stderr)
        return 2
    try:
        cfg = build_config(ns)
    except ParameterError as exc:
        report = CheckReport([CheckLine("configuration", FAIL, str(exc), "change what the message names")])
        _print(report, {}, ns.json)
        return report.exit_code
    if cfg.options.backend != "mavlink":
        print("offboard check: talks MAVLink itself (a --backend mavsdk flight uses the same link and streams)",
              file=sys.stderr)
    report, extra = asyncio.run(run_check(cfg, ns.window, lambda t: print(f"offboard check: {t}", file=sys.stderr)))
    _print(report, extra, ns.json)
    return report.exit_code


def _print(report: CheckReport, extra: dict[str, object], as_json: bool) -> None:
    if as_json:
        print(json.dumps({**report.as_dict(), "tlog": extra.get("tlog")}, indent=1, default=str))
    else:
        sys.stdout.write(report.render())


if __name__ == "__main__":
    sys.exit(main())
