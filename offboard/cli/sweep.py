"""``offboard sweep``: sweeps of desired physics (and any other input) over the simulator's scenarios or over
emulator flights, on Ray or in this process.

::

    offboard sweep SCENARIO [--case N] [--desired FILE] (--grid NAME=SPEC ... | --random N --grid NAME=RANGE ...)
                            [--seed S] [--set NAME=VALUE ...] [--out DIR] [--executor ray|local] [--workers N]
                            [--address ADDR] [--plot METRIC ...] [--yes] [--max-cases N] [--strict]
                            [--retry-failed]
    offboard sweep flight --task-file FILE [--world FILE] [--desired FILE] [--vehicle FILE] [--duration S] ...

``SCENARIO`` is ``fig3``, ``fig4``, ``fig6``, ``fig7`` or a scenario file (the simulator, :mod:`sim.sweep_scenario`;
cases batched), or ``flight``: each case one lockstep flight of the app against the emulator at full speed
(:mod:`offboard.sweep.flight`). Specs: :mod:`offboard.sweep.design`. The table, resuming, executors:
:mod:`offboard.sweep.engine`, docs/sweep.md.

This module imports the simulator only when a scenario sweep is asked for (:mod:`offboard.cli.main` rule).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from offboard.cli.args import HelpFormatter
from offboard.physics.params import ParameterError
from offboard.sweep.design import Axis, DesignError, parse_axis
from offboard.sweep.engine import DEFAULT_MAX_CASES, SEED_PATH, plan, run_sweep
from offboard.sweep.executor import Executor, ray_available
from offboard.sweep.table import SweepError

__all__ = ["main"]


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(allow_abbrev=False, prog="offboard sweep", formatter_class=HelpFormatter,
                description="Sweep desired physics (or any input) over a scenario of the simulator or over "
                "emulator flights; one table of every input and metric, resumable.")
    p.add_argument("scenario", help="fig3, fig4, fig6, fig7, a scenario TOML file, or 'flight' (emulator flights)")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=SPEC",
                   help="a swept input: NAME a dotted path (desired.mass, contact.ceiling.height, desired.inertia, "
                        "desired.damping_rot[2], seed); SPEC a list 0.5,1,2, lin:A:B:N, log:A:B:N or int:A:B "
                        "(with --random: the range lin:A:B, log:A:B, int:A:B or a list; default: none)")
    p.add_argument("--random", type=int, metavar="N",
                   help="N random cases over the --grid ranges instead of the grid (default: the grid)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random design and of every case (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a fixed input written into every case (a TOML value; default: none)")
    p.add_argument("--case", type=int, default=1, metavar="N",
                   help="scenario: the [[case]] to start from, counted from 1 as offboard scenario and the sweep's "
                        "own case numbers count (default 1)")
    p.add_argument("--desired",
                   help="a desired-physics TOML ([desired]) over the scenario's or the flight's (default: none)")
    p.add_argument("--out", default="out/sweep", help="output directory: results.csv, plots (default out/sweep)")
    p.add_argument("--executor", choices=("ray", "local"), default=None,
                   help="ray (default when installed: a local Ray, or --address) or local (this process)")
    p.add_argument("--workers", type=int, default=None, help="parallel tasks of a local Ray (default: the cores)")
    p.add_argument("--address", help="an existing Ray cluster (e.g. ray://head:10001 or auto); refused when it runs "
                                     "another version of the package (default: none, a local Ray)")
    p.add_argument("--plot", action="append", default=[], metavar="METRIC",
                   help="write DIR/METRIC.png: a heat map over the first two swept inputs (or lines of one; "
                        "default: none)")
    p.add_argument("--yes", action="store_true", help="run a design larger than --max-cases")
    p.add_argument("--max-cases", type=int, default=DEFAULT_MAX_CASES,
                   help=f"cases a design may have without --yes (default {DEFAULT_MAX_CASES})")
    p.add_argument("--strict", action="store_true", help="refuse the sweep if any case is invalid (default: list "
                                                          "and skip them)")
    p.add_argument("--retry-failed", action="store_true",
                   help="resuming: run again the cases the table holds as failed (status error)")
    p.add_argument("--no-batch", action="store_true", help="scenario: every case through the single-case runner")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    f = p.add_argument_group("flight (SCENARIO = flight)")
    f.add_argument("--task-file",
                   help="task TOML of the flight (config/tasks/*.toml; no default: a flight sweep needs it)")
    f.add_argument("--world", help="emulator world TOML (config/emulator/*.toml; default: none)")
    f.add_argument("--vehicle", help="vehicle TOML (default config/vehicles/quad_x.toml)")
    f.add_argument("--duration", type=float,
                   help="the flight's --duration [s] (hover and step tasks; default: the task file's)")
    f.add_argument("--flight-timeout", type=float, default=300.0,
                   help="wall-time limit [s] of one flight (default 300); beyond it the case is an error")
    return p


def _fixed(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for text in items:
        if "=" not in text:
            raise _ArgError(f"--set {text!r}: write NAME=VALUE, e.g. contact.stiffness=3000")
        name, value = (s.strip() for s in text.split("=", 1))
        try:
            out[name] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[name] = value
    return out


def _runner(ns: argparse.Namespace) -> Any:
    if ns.scenario == "flight":
        from offboard.sweep.flight import FlightRunner

        if not ns.task_file:
            raise _ArgError("a flight sweep needs --task-file FILE (config/tasks/*.toml)")
        return FlightRunner(ns.task_file, world=ns.world, desired=ns.desired, vehicle=ns.vehicle,
                            duration=ns.duration, timeout=ns.flight_timeout)
    for opt in ("task_file", "world", "vehicle", "duration"):
        if getattr(ns, opt) is not None:
            raise _ArgError(f"--{opt.replace('_', '-')} is for flight sweeps (SCENARIO = flight)")
    try:
        module = importlib.import_module("sim.sweep_scenario")  # the simulator, only when asked for
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == "sim" or exc.name.startswith("sim.")):
            raise SweepError(f"the simulator package 'sim' is not installed here ({exc})") from None
        raise
    return module.ScenarioRunner(ns.scenario, case=ns.case, desired_file=ns.desired, batch=not ns.no_batch)


def _error(message: str) -> int:
    print(f"offboard sweep: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard sweep`` entry point; exit code 0 when the sweep ran (failed cases are in the table), 2 for bad
    arguments, an invalid design or a refused table / cluster (the message says what to change)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        ns = parser.parse_args(argv)
        if not ns.grid:
            raise _ArgError("give at least one --grid NAME=SPEC")
        axes: list[Axis] = [parse_axis(g) for g in ns.grid]
        fixed = _fixed(ns.set)
        if ns.random is not None and ns.random < 1:
            raise _ArgError(f"--random needs N >= 1, got {ns.random}")
        kind = ns.executor or ("ray" if ray_available() or ns.address else "local")
        workers = ns.workers if ns.workers is not None else (os.cpu_count() or 1)
    except (_ArgError, DesignError) as exc:  # one line, as every offboard command's (offboard.cli.args)
        return _error(f"{exc} (see offboard sweep --help)")
    try:
        runner = _runner(ns)
        for a in axes:
            if a.path == SEED_PATH and any(not isinstance(v, int) or isinstance(v, bool) for v in a.values):
                raise _ArgError("--grid seed takes integers (e.g. seed=int:1:8)")
        the_plan = plan(runner, axes, random_n=ns.random, seed=ns.seed, max_cases=ns.max_cases, yes=ns.yes,
                        strict=ns.strict, fixed=fixed)
        executor = Executor(kind, workers, ns.address)
        print(f"offboard sweep: {runner.kind}: {the_plan.size} cases ({len(the_plan.invalid)} invalid), executor "
              f"{kind}" + (f" at {ns.address}" if ns.address else f" with {workers} workers" if kind == "ray" else ""),
              file=sys.stderr)
        out = Path(ns.out)
        summary, table = run_sweep(runner, the_plan, out, executor, show_progress=not ns.no_progress,
                                   retry_failed=ns.retry_failed)
    except _ArgError as exc:
        return _error(str(exc))
    except (SweepError, DesignError, ParameterError) as exc:
        return _error(str(exc))
    plots = []
    for metric in ns.plot:
        try:
            from offboard.sweep.plot import plot_metric

            plots.append(plot_metric(table, metric, axes, out / f"{metric}.png", random=ns.random is not None,
                                     title=f"{runner.kind}: {metric}", docs=runner.metric_docs,
                                     units=getattr(runner, "units", None)))
        except ImportError as exc:
            print(f"offboard sweep: no plot: matplotlib is not installed ({exc}); install the 'plot' extra",
                  file=sys.stderr)
            break
        except ValueError as exc:
            return _error(str(exc))
    print(f"{summary.total} cases: {summary.ok} ok, {summary.failed} failed, {summary.invalid} invalid, "
          f"{summary.resumed} already done; {summary.ran} run in {summary.wall_s:.1f} s")
    print(f"table: {summary.table}")
    for p in plots:
        print(f"plot: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
