"""The one line that ends a flight: its outcome, the headline figures and where its records went.

``offboard fly`` prints it last (after ``exit: …`` and how the vehicle was left), e.g.::

    result: ok (exit code 0); position error 0.21 m max / 0.15 m rms (estimate), loop 250.0 Hz (vehicle time),
    0 missed cycles; CSV logs/flight-20261224-213544.csv, .tlog logs/flight-20261224-213544.tlog, summary s.json

(one line in the terminal). It is made from the ``--summary-json`` document (:meth:`RunStats.summary`), so the
line and the file cannot disagree.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["OUTCOMES", "result_line"]

OUTCOMES = {"ok": "ok", "interrupted": "interrupted", "refused": "refused", "failsafe": "failsafe",
            "timeout": "timed out", "aborted": "aborted", "yielded": "yielded", "error": "error"}
"""The word the line gives each kind of end (:data:`offboard.flight.outcome.EXIT_CODES`)."""


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def result_line(kind: str, code: int, summary: Mapping[str, Any], summary_path: str | None) -> str:
    """The flight's result line (see the module docstring).

    Parameters
    ----------
    kind : str
        How the run ended (a key of :data:`OUTCOMES`; another word is printed as it is).
    code : int
        The process exit code.
    summary : mapping
        The run's summary document: ``position_error_max_m`` / ``_rms_m`` [m] (against the estimate, while
        holding the hover point), ``truth_error_max_m`` / ``_rms_m`` [m], ``loop_rate_hz_vehicle`` [Hz],
        ``control_steps`` (the cycles that ran the law: the CSV's rows; ``cycles`` when absent, which also counts
        the neutral ones on the ground), ``missed_cycles``, ``csv`` and ``tlog`` (paths, or None when not written).
    summary_path : str or None
        Where ``--summary-json`` was written (None: not asked for).
    """
    parts: list[str] = []
    emax, erms = _num(summary.get("position_error_max_m")), _num(summary.get("position_error_rms_m"))
    if emax is not None and erms is not None:
        err = f"position error {emax:.2f} m max / {erms:.2f} m rms (estimate)"
        tmax, trms = _num(summary.get("truth_error_max_m")), _num(summary.get("truth_error_rms_m"))
        if tmax is not None and trms is not None:
            err += f", {tmax:.2f} / {trms:.2f} m (truth)"
        parts.append(err)
    steps = int(summary.get("control_steps", summary.get("cycles")) or 0)
    rate = _num(summary.get("loop_rate_hz_vehicle"))
    if steps:
        loop = f"loop {rate:.1f} Hz (vehicle time)" if rate is not None else "loop rate unknown"
        parts.append(f"{loop}, {steps} control steps, {int(summary.get('missed_cycles') or 0)} missed cycles")
    else:
        parts.append("no control step")
    files = [f"{name} {summary[key]}" for name, key in (("CSV", "csv"), (".tlog", "tlog")) if summary.get(key)]
    if summary_path:
        files.append(f"summary {summary_path}")
    head = f"result: {OUTCOMES.get(kind, kind)} (exit code {code}); " + ", ".join(parts)
    return head + ("; " + ", ".join(files) if files else "; no log written")
