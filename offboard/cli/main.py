"""The ``offboard`` command: one entry point that dispatches to each subcommand's own parser.

Before dispatching it makes a bad option or value a one-line error with a pointer to ``--help``
(:func:`offboard.cli.args.install_one_line_errors`), for every subcommand.

Subcommands and the modules that implement them (each has ``main(argv) -> int``):

* ``fly``        — :mod:`offboard.cli.fly`: fly the reshaped quadrotor over MAVLink.
* ``check``      — :mod:`offboard.cli.check`: everything that can be known before arming, in one report.
* ``config``     — :mod:`offboard.config.fly`: ``offboard config show`` prints the effective configuration.
* ``plot``       — :mod:`offboard.records.plot`: a flight's CSV (and .tlog) as a PNG.
* ``identify``   — :mod:`offboard.identification.identify`: rate-loop time constants and hover thrust from rate
  steps flown in a steady hover, or from a flight's .tlog.
* ``replay``     — :mod:`offboard.cli.replay`: a flight's .tlog through the control cycle (the same or another
  desired body): the CSV and plot it would have produced.
* ``sweep``      — :mod:`offboard.cli.sweep`: sweeps of desired physics over the scenarios (simulator, imported only
  then) or over emulator flights, on Ray.
* ``scenario``   — :mod:`sim.scenarios`: the paper's experiments (simulator; not needed on a companion computer).
* ``emulate``    — :mod:`sim.emulator.cli`: the MAVLink PX4 / ArduPilot emulator.
* ``demo``       — the README's ``make demo`` job.

Only this module refers to :mod:`sim`, and only when such a subcommand is asked for, so the library code of
:mod:`offboard` runs on a companion computer without the simulator.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from offboard.cli.args import install_one_line_errors

_COMMANDS: dict[str, tuple[str, str]] = {
    "fly": ("offboard.cli.fly", "fly the reshaped quadrotor over MAVLink (PX4 OFFBOARD / ArduPilot GUIDED_NOGPS)"),
    "check": ("offboard.cli.check", "check a vehicle and its link before a flight (nothing armed or commanded)"),
    "config": ("offboard.config.fly", "show the effective configuration (offboard config show ...)"),
    "plot": ("offboard.records.plot", "turn a flight's CSV (and .tlog) into a PNG"),
    "identify": ("offboard.identification.identify", "fly rate steps in a steady hover (or read a .tlog) and fit "
                 "the autopilot's rate-loop time constants and hover thrust"),
    "verify": ("offboard.cli.verify", "fly eta* and z_rho steps (or read a CSV) and fit the body the vehicle became"),
    "replay": ("offboard.cli.replay", "replay a flight's .tlog through the control cycle (the same or another desired "
               "body): the CSV and plot it would have produced"),
    "sweep": ("offboard.cli.sweep", "sweep desired physics (or any input) over a scenario or emulator flights, on Ray: "
              "one table, resumable, plots"),
    "scenario": ("sim.scenarios", "run one of the paper's experiments (fig3, fig4, fig6, fig7) in the simulator"),
    "emulate": ("sim.emulator.cli", "run the MAVLink PX4 / ArduPilot emulator (also python -m sim)"),
    "demo": ("offboard.cli.demo", "the README's demo: simulator / emulator runs that write figures"),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(allow_abbrev=False,
        prog="offboard",
        description="IDA-PBC offboard control: make a quadrotor behave like a different physical body.",
        epilog="Run 'offboard COMMAND --help' for the options of one command.",
    )
    p.add_argument("command", choices=sorted(_COMMANDS), help="; ".join(f"{k}: {v[1]}" for k, v in _COMMANDS.items()))
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments of the command")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``offboard`` console script; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        _parser().print_help()
        return 0 if argv else 2
    install_one_line_errors()
    ns = _parser().parse_args(argv[:1])
    module_name = _COMMANDS[ns.command][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == module_name or module_name.startswith(exc.name + ".")):
            where = "the simulator package 'sim'" if module_name.startswith("sim") else module_name
            print(f"offboard {ns.command}: {where} is not installed here ({exc})", file=sys.stderr)
            return 2
        raise
    if ns.command == "emulate":  # the emulator names itself as it was run
        return int(module.main(argv[1:], prog="offboard emulate") or 0)
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
