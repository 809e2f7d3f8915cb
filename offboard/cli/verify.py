"""``offboard verify``: the body the vehicle actually became, measured from a flight (issue 22).

``offboard verify --help`` (:data:`_DESCRIPTION`) says how it is run and what it reports; the method is in
:mod:`offboard.verification.fit` and docs/verify.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from offboard.cli.args import ExitError

__all__ = ["main", "verify_csv"]

_DESCRIPTION = """``offboard verify``: the body the vehicle actually became, measured from a flight.

Two modes::

    offboard verify --connect URL --arm [fly options] [--tolerance 0.1] [--json] [--out DIR]
    offboard verify --from-csv FLIGHT.csv [--vehicle FILE] [--desired FILE | desired flags] [--tolerance 0.1]

The first flies the verification task (offboard/tasks/verify.py; the same app and configuration path as
``offboard fly --task verify``): take off, hold, then per rotational axis 4 x --repeats eta* steps (+A, 0, -A,
0: both directions) on top of the position hold, each window until the desired body has settled, and pairs of
z_rho steps (+dz, -dz) along thrust, sized to --max-tilt and the thrust limits. Then it fits, per axis, the
closed loop the law promises (N eta'' + K_R eta' + K_P (eta - eta*) = 0; along thrust
m_d u' = -k_T u + (m_d/m)(z_rho - m g cos(phi) cos(theta)) with the vehicle file's drag and rotor lag), by output
error over the step windows, with 95 % intervals from a jackknife over blocks of two neighbouring windows
(single windows below six), and says per axis the loop's delay and the actuation's gain (realised / asked
acceleration). The second fits a recorded flight; give the desired body and vehicle file it flew with (the
same flags, and --autopilot px4|ardupilot for the rate-loop gains it flew with).

On the rates output the report ends with the rate loop's gains: the angular acceleration the autopilot's rate
loop realised per one asked, per axis, and the [rate_loop] gains_<autopilot> entry that would ask what the loop
realises; --write-rate-gains writes it into the vehicle file after a completed flight (docs/verify.md).

Only the ratios are identifiable from free flight: eta* steps fix K_P/N and K_R/N, z_rho steps k_T/m_d and 1/m.
The report gives N, K_R and m_d in the gauge K_P and k_T as desired (docs/verify.md says why and what a
mis-scaled plant then looks like), and the z_rho gain's mass 1/b against the vehicle file's m.

Exit codes: 0 every ratio within --tolerance, the body fitted in the law's loop and the body as flown (the loop's
delay left in it) both; 3 one is not (named); 2 the record cannot support a fit (no steps, too
few, saturation, a flight that did not complete — failsafe, abort, yield —, a window that never settled, each
named) or a bad configuration; 1 a link error before any record.
"""


def _parser() -> argparse.ArgumentParser:
    from offboard.cli.args import RawHelpFormatter, plain
    from offboard.config.fly import add_config_arguments

    p = argparse.ArgumentParser(allow_abbrev=False, prog="offboard verify", description=plain(_DESCRIPTION),
                                formatter_class=RawHelpFormatter)
    v = p.add_argument_group("verification")
    v.add_argument("--from-csv", default=None, help="verify a recorded flight's CSV (default: none, fly)")
    v.add_argument("--tolerance", type=float, default=0.10,
                   help="largest |achieved/desired - 1| for exit 0 (default 0.1)")
    v.add_argument("--json", action="store_true", help="print the report as JSON (the flight's messages on stderr)")
    v.add_argument("--out", default=None, help="directory of the PNG and JSON report (default: the log directory)")
    v.add_argument("--repeats", type=int, default=None, help="(+A, 0, -A, 0) cycles per axis (default 2)")
    v.add_argument("--thrust-pairs", type=int, default=None, help="(+dz, -dz) z_rho pairs (default 3; 0: none)")
    v.add_argument("--axes", default=None, help="rotational axes to step, e.g. roll,pitch (default all three)")
    v.add_argument("--position-hz", dest="position_hz", type=float, default=None,
                   help="LOCAL_POSITION_NED rate to request [Hz] (default 50): the law's velocity is up to one "
                        "period old, which the thrust axis shows as a lighter m_d (docs/verify.md)")
    v.add_argument("--write-rate-gains", action="store_true",
                   help="on the rates output, write the measured rate-loop gains into the vehicle file's "
                        "[rate_loop] gains_<autopilot> after a completed flight (default: only report them)")
    add_config_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard verify`` (see ``offboard verify --help``); returns the exit code."""
    p = _parser()
    ns = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if ns.from_csv is None:
            csv_path, flight = _fly(p, ns)
        else:
            csv_path, flight = Path(ns.from_csv), None
        return _verify_and_report(ns, csv_path, flight)
    except ExitError as done:
        return done.code


def _config(ns: argparse.Namespace) -> Any:
    """The flight configuration of ``ns`` with the verify flags in its ``[verify]`` table.

    Raises
    ------
    ParameterError
    """
    from offboard.config.fly import build_config

    ns.task = "verify"
    cfg = build_config(ns)
    over: dict[str, Any] = {}
    if ns.repeats is not None:
        over["repeats"] = ns.repeats
    if ns.thrust_pairs is not None:
        over["thrust_pairs"] = ns.thrust_pairs
    if ns.axes is not None:
        over["axes"] = tuple(a.strip() for a in ns.axes.split(",") if a.strip())
    if cfg.task.verify.window is None:  # each rotational window 1.5 × the desired body's 5 % settling time + 1 s
        from offboard.tasks.verify import settling_time

        d = cfg.desired
        ts = [settling_time(d.stiffness[i][i] / d.inertia[i][i], d.damping_rot[i][i] / d.inertia[i][i])
              for i in range(3)]
        over["window"] = tuple(min(max(1.5 * t + 1.0, 2.0), 60.0) for t in ts)
    if over:
        from offboard.tasks.verify import VerifyParams

        params = VerifyParams(**{**cfg.task.verify.__dict__, **over})
        cfg = replace(cfg, task=replace(cfg.task, verify=params))
    return cfg


def _fly(p: argparse.ArgumentParser, ns: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """Fly the verification task; the CSV it wrote and the flight's outcome.

    Raises
    ------
    ExitError
        2 for an invalid configuration (nothing sent); the flight's code when it left no CSV.
    """
    from offboard.cli.fly import fly, make_app
    from offboard.physics.params import ParameterError

    if ns.connect is None and ns.link is None:
        p.error("give --connect URL (or --link FILE) to fly the verification, or --from-csv FILE to verify a record")
    if ns.task not in (None, "verify"):
        p.error(f"offboard verify flies --task verify, not --task {ns.task}")
    try:
        cfg = _config(ns)
        if ns.write_rate_gains and cfg.options.output != "rates":
            raise ParameterError(f"--write-rate-gains calibrates the rates output's rate loop; --output "
                                 f"{cfg.options.output} has none")
        app = make_app(cfg, out=sys.stderr)
    except ParameterError as exc:
        print(f"offboard verify: invalid configuration, nothing was sent: {exc}", file=sys.stderr)
        raise ExitError(2) from None

    code = fly(app)
    flight = {"exit_code": code, "exit_reason": app.stats.exit_reason, "csv": app.stats.extra.get("csv"),
              "tlog": app.stats.extra.get("tlog"), "autopilot": app.stats.extra.get("autopilot"),
              "output": cfg.options.output, "backend": cfg.options.backend, "log_dir": cfg.options.log_dir}
    if not flight["csv"] or not Path(flight["csv"]).is_file():
        print(f"offboard verify: the flight left no record ({flight['exit_reason']})", file=sys.stderr)
        raise ExitError(code or 1)
    return Path(flight["csv"]), flight


def verify_csv(csv_path: str | Path, cfg: Any, tolerance: float = 0.10) -> Any:
    """Verify a flight's CSV against the desired body and vehicle file of ``cfg`` (a FlyConfig).

    Returns
    -------
    offboard.verification.analysis.Verification

    Raises
    ------
    OSError, ValueError
        When the CSV cannot be read or the tolerance is invalid.
    """
    import numpy as np

    from offboard.flight.assembly import motor_lead_params
    from offboard.verification.analysis import VerifyRules, verify
    from offboard.verification.fit import ThrustPlant
    from offboard.verification.record import load_csv

    af = cfg.airframe
    record = load_csv(csv_path)
    plant = ThrustPlant(af.drag[2] / af.mass, af.motor_time_constant, af.gravity)
    return verify(record, cfg.desired, af.mass, plant, VerifyRules(tolerance=tolerance), np.asarray(af.inertia),
                  motor_lead_params(cfg))


def _verify_and_report(ns: argparse.Namespace, csv_path: Path, flight: dict[str, Any] | None) -> int:
    from offboard.physics.params import ParameterError
    from offboard.verification.analysis import EXIT_REFUSED
    from offboard.verification.report import plot_windows, table

    try:
        cfg = _config(ns)
        v = verify_csv(csv_path, cfg, ns.tolerance)
    except (OSError, ValueError, ParameterError) as exc:
        print(f"offboard verify: {exc}", file=sys.stderr)
        return 2
    if flight is not None and not str(flight["exit_reason"]).endswith(": complete"):
        v.problems.insert(0, f"the flight did not complete: {flight['exit_reason']} (exit code "
                             f"{flight['exit_code']})")
        v.exit_code = EXIT_REFUSED
    out_dir = Path(ns.out) if ns.out else csv_path.parent
    result = v.as_dict()
    result["csv"] = str(csv_path)
    result["flight"] = flight
    result["desired"] = {"mass": cfg.desired.mass, "inertia": cfg.desired.inertia,
                         "stiffness": cfg.desired.stiffness, "damping_thrust": cfg.desired.damping_thrust,
                         "damping_rot": cfg.desired.damping_rot}
    result["vehicle"] = cfg.vehicle_file
    gains, gains_hint = _rate_gains(ns, cfg, flight, v)
    result["rate_loop_gains"] = gains.as_dict() if gains is not None else None
    written = _write_gains(ns, cfg, flight, gains)
    if written is not None:
        result["rate_loop_gains"]["written"] = written
    png = None
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        stem = csv_path.name.removesuffix(".gz").removesuffix(".csv")
        png = plot_windows(v, out_dir / f"{stem}-verify.png", title=f"offboard verify: {csv_path.name}")
        (out_dir / f"{stem}-verify.json").write_text(json.dumps(result, indent=2), encoding="utf-8")
    except OSError as exc:
        print(f"offboard verify: cannot write the report into {out_dir}: {exc}", file=sys.stderr)
    result["png"] = str(png) if png else None
    if ns.json:
        print(json.dumps(result, indent=2))
    else:
        print(table(v))
        if gains is not None:
            print(gains.line())
        elif gains_hint:
            print(gains_hint)
        if png:
            print(f"plot: {png}")
    if v.exit_code == EXIT_REFUSED:
        print("offboard verify: " + "; ".join(v.problems), file=sys.stderr)
    return v.exit_code


def _rate_gains(ns: argparse.Namespace, cfg: Any, flight: dict[str, Any] | None, v: Any) -> tuple[Any, str | None]:
    """The rate loop's gains of a rates-path record (:mod:`offboard.verification.calibration`), or None and why not.

    A flight knows its output and autopilot. A record from its CSV does not (the CSV carries neither): its gains are
    offered only for an explicit ``--output rates``, against the vehicle file's ``gains_<autopilot>`` of an explicit
    ``--autopilot`` (taken as the ones it flew with).
    """
    from offboard.verification.calibration import rate_gains

    if not v.loop or cfg.options.output != "rates":
        return None, None
    if flight is not None:
        autopilot = flight["autopilot"]
    elif ns.output != "rates":
        return None, ("  rate loop gains: not offered (a CSV does not say its output): give --output rates and "
                      "--autopilot px4|ardupilot for a record flown on the rates output")
    else:
        autopilot = cfg.options.autopilot
    known = autopilot in ("px4", "ardupilot")
    in_effect = cfg.airframe.rate_gains(autopilot) if known else (1.0, 1.0, 1.0)
    return rate_gains(v.loop, in_effect, autopilot if known else None), None


def _write_gains(ns: argparse.Namespace, cfg: Any, flight: dict[str, Any] | None, gains: Any) -> str | None:
    """``--write-rate-gains``: the vehicle file written (its path), or None (not asked, or refused: said why)."""
    if not getattr(ns, "write_rate_gains", False):
        return None
    from offboard.verification.calibration import write_rate_gains

    why = None
    if flight is None:
        why = "--write-rate-gains needs a flight (not --from-csv)"
    elif not str(flight["exit_reason"]).endswith(": complete"):
        why = f"the flight did not complete ({flight['exit_reason']})"
    elif gains is None:
        why = "no loop was measured on the rates output"
    if why is None:
        try:
            done = write_rate_gains(cfg.vehicle_file, gains)
        except (OSError, ValueError) as exc:
            why = str(exc)
        else:
            print(f"offboard verify: wrote [rate_loop] {gains.key} = {list(done)} into {cfg.vehicle_file}",
                  file=sys.stderr)
            return str(cfg.vehicle_file)
    print(f"offboard verify: the vehicle file was not changed: {why}", file=sys.stderr)
    return None


if __name__ == "__main__":
    sys.exit(main())
