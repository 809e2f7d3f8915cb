"""``offboard replay``: what a flight's control cycle would have commanded, from its .tlog, with any desired body.

Usage::

    offboard replay logs/flight-20261218-015649.tlog --task hover --duration 1          # the flight's own body
    offboard replay logs/flight-20261218-015649.tlog --task hover --desired-inertia 3,3,3 --out replays/

The frames the flight received (every frame of the .tlog not from the app's own ids, ``--link``; compid 191 by
default) go in their recorded order through the real receive path (:class:`~offboard.vehicle.mavlink_backend.
MavlinkBackend`, offline) into a real :class:`~offboard.flight.supervisor.FlightSupervisor` and its
:class:`~offboard.flight.cycle.ControlCycle`, configured by the same flags as ``offboard fly`` (the vehicle, the
desired body, the task, ``--output``, ``--wrench`` …). The supervisor's phases are read from what the app sent:
streaming from its first setpoint, the task from its first non-neutral one (in the air: from the heartbeat
showing the offboard mode), leaving from its exit-mode command, the end after its last setpoint; the autopilot
from its heartbeat, home from HOME_POSITION (else the first position). The local clock of each frame is its .tlog
stamp (Unix time [s]): the only time a .tlog holds. The replay is open loop: the vehicle's recorded telemetry,
whatever the new body would have commanded.

It writes the flight's CSV (:mod:`offboard.records.sinks`; ``--csv``, default ``OUT/STEM-replay.csv``) and its
plot beside it (:func:`offboard.records.plot.plot_flight`, with the .tlog's modes and motor outputs; matplotlib is
the ``plot`` extra), and prints the messages and samples replayed, the cycles, and how many setpoints equal the
recorded ones (stamp and values packed as float32, as MAVLink sends them).

Exit codes: 0 replayed, 2 refused (missing file, not a .tlog, no autopilot heartbeat, no setpoint from the app,
invalid configuration), 1 an error inside the replay.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path

from offboard.cli.args import HelpFormatter
from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.replay import SETPOINT_MESSAGES, ReplayError, TlogReplay, replay_tlog
from offboard.physics.params import ParameterError
from offboard.records.plot import INSTALL_HINT, PlotError, plot_flight

__all__ = ["IGNORED", "main", "parser", "summary_lines"]

PROG = "offboard replay"
IGNORED = ("--connect", "--signing-key", "--zenoh", "--zenoh-mode", "--zenoh-timeout", "--link-silence", "--lockstep",
           "--arm", "--dry-run", "--exit-mode", "--set-guid-options", "--backend", "--log-dir", "--summary-json",
           "--no-status", "--mavsdk-log-console", "--truth")
"""``offboard fly`` options a replay has no use for (it reads a .tlog: no link, no vehicle to command, no live
output): not in ``--help``, and refused when given."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(allow_abbrev=False,
        prog=PROG,
        formatter_class=HelpFormatter,
        description="Replay a flight's .tlog through the control cycle (the same or another desired body) and write "
                    "the CSV and plot that flight would have produced. Configuration flags as for 'offboard fly' "
                    "(those of the link and of the live flight are not used).")
    p.add_argument("tlog", help="the flight's .tlog (written by offboard fly into --log-dir)")
    p.add_argument("--csv", default=None, help="CSV to write (default: OUT/STEM-replay.csv); the PNG goes beside it")
    p.add_argument("--out", default=None, help="folder of the CSV and PNG (default: the .tlog's folder)")
    p.add_argument("--title", default=None, help="the plot's title (default: 'replay of STEM')")
    p.add_argument("--no-plot", dest="plot", action="store_false", help="write the CSV only")
    add_config_arguments(p)
    for action in p._actions:  # parsed (to be refused by name), not shown
        if set(action.option_strings) & set(IGNORED):
            action.help = argparse.SUPPRESS
    return p


def _ignored_given(p: argparse.ArgumentParser, ns: argparse.Namespace) -> list[str]:
    """The :data:`IGNORED` options given on the command line (their value is not the parser's default)."""
    return [a.option_strings[0] for a in p._actions
            if set(a.option_strings) & set(IGNORED) and getattr(ns, a.dest) != a.default]


def _matplotlib_available() -> bool:
    return importlib.util.find_spec("matplotlib") is not None


def summary_lines(res: TlogReplay, output: str) -> list[str]:
    """What ``offboard replay`` prints about a replay (``output``: the replay's ``--output``)."""
    sup = res.replay.sup
    sent = res.sent
    neutral = sum(o.neutral for o in sent)
    lines = [f"replayed {res.received} received messages ({res.attitude_samples} ATTITUDE samples): "
             f"{sup.stats.cycles} cycles, {len(sent)} setpoints ({neutral} neutral)"]
    mine = SETPOINT_MESSAGES[output == "actuator"]
    n = len(res.recorded)
    if not res.compared:
        lines.append(f"setpoints not compared: the flight sent {res.phases.setpoint_type}, this replay computes "
                     f"{mine} (--output {output})")
    elif len(sent) == n:
        lines.append(f"{res.equal} of {n} setpoints equal the recorded ones (float32)")
    else:
        lines.append(f"{res.equal} of {n} recorded setpoints equal the replayed ones (float32); the replay computed "
                     f"{len(sent)} to send")
    for reason in res.replay.failsafes:
        lines.append(f"the replay raised a failsafe: {reason}")
    if res.undecoded:
        lines.append(f"warning: {res.undecoded} bytes of the .tlog could not be decoded (skipped)")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``offboard replay``; returns the exit code (0 replayed, 2 refused)."""
    p = parser()
    ns = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    given = _ignored_given(p, ns)
    if given:
        print(f"{PROG}: {', '.join(given)}: not used by a replay, which reads the .tlog (no link, nothing commanded); "
              "drop it", file=sys.stderr)
        return 2
    tlog = Path(ns.tlog)
    try:
        cfg = build_config(ns)
    except ParameterError as exc:
        print(f"{PROG}: invalid configuration: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(ns.out) if ns.out else tlog.parent
    csv = Path(ns.csv) if ns.csv else out_dir / f"{tlog.stem}-replay.csv"
    try:
        if not tlog.is_file():
            raise ReplayError(f"{tlog}: no such file")
        csv.parent.mkdir(parents=True, exist_ok=True)
        res = replay_tlog(tlog, cfg, csv)
    except ReplayError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except ParameterError as exc:  # a part of the cycle that the configuration makes invalid
        print(f"{PROG}: invalid configuration: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: cannot write {csv}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug, not the input: its words, never a traceback
        print(f"{PROG}: error while replaying {tlog}: {exc!r}", file=sys.stderr)
        return 1
    for line in summary_lines(res, cfg.options.output):
        print(line)
    print(f"wrote {csv} ({res.csv_rows} rows)")
    if not ns.plot:
        return 0
    if not _matplotlib_available():
        print(f"no plot: the plot needs matplotlib: {INSTALL_HINT}")
        return 0
    try:
        png, _ = plot_flight(csv, tlog, csv.with_suffix(".png"), ns.title or f"replay of {tlog.stem}", find_tlog=False)
    except PlotError as exc:
        print(f"no plot: {exc}")
        return 0
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
