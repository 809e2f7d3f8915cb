"""Write the fault matrix's report from the cells one run measured (``FAULTS_OUT``'s ``<cell id>.json``).

Usage: ``python -m tests.faults.report OUT_DIR REPORT.md``. ``make faults`` writes docs/faults.md with it, ``make
test`` out/faults.md (the tree is not touched by a test run). Every cell of :mod:`tests.faults.cells` (and the
NaN/Inf cells of :mod:`tests.faults.test_nonfinite_cells`) must have a result; a missing one is an error (the run
did not try it) and nothing is written.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from tests.faults.cells import FLIGHT_CELLS, REPLAY_CELLS
from tests.faults.test_nonfinite_cells import CELLS as NONFINITE_CELLS

HEAD = """# The fault matrix: every cell tried

Written by `tests/faults/report.py` from the outcomes the cells measured in one run: `make faults` writes
docs/faults.md, `make test` (every cell is one of its tests, `tests/faults/`) out/faults.md. Generated {when} UTC.
Source of every figure: that run.

Each cell asserts: no crash, no non-finite setpoint, its expected outcome, and that the summary counts what was
refused. Outcomes: **same** = every setpoint bit for bit the recorded flight's (hostile traffic injected into a
recorded hover `px4_hover_rates` / slide `px4_slide_sensor` of tests/golden, through the real codec, binding,
backend, supervisor and control cycle); **complete** = the flight completed within its bounds (hover: max truth
error < 0.10 m in the 2 s hold; slide: 0.24..0.39 m slid at <= 0.5 m/s, in contact (> 0.3 N) and < 1 cm into the
ceiling); **abort** = the slide task aborted to its hold at one of its own bounds (exit code 3), named in the
reason (x speed beyond 0.5 m/s filtered, applied in every phase in contact; contact lost; overrun), the truth's x
speed <= 1 m/s and the tip < 2 cm into the ceiling; **failsafe** = the app stopped commanding with the reason
shown (exit code 3); **yield** = the autopilot's own failsafe took the vehicle and the app yielded (exit 4) and
never re-engaged; **refused** = the input was refused (the supervisor fails safe on it) before it could reach a
setpoint. Flight cells fly the app against the emulator in lockstep (`--fault api:SPEC`, both directions of the
API link).

A cell marked **FAILED** measured an outcome other than the expected one (its test failed in that run). See
[signing.md](signing.md) for the trust rules these cells check.
"""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _measured(doc: dict[str, Any]) -> str:
    m = dict(doc["measured"])
    keys = [k for k in m if k not in ("reason", "problems") and m[k] not in (0, "", None)]
    return ", ".join(f"{k} {_fmt(m[k])}" for k in keys)


def main(argv: list[str]) -> int:
    src, dst = Path(argv[0]), Path(argv[1])
    docs = {p.stem: json.loads(p.read_text()) for p in sorted(src.glob("*.json"))}
    cells = [*FLIGHT_CELLS, *REPLAY_CELLS, *NONFINITE_CELLS]
    missing = [c.id for c in cells if c.id not in docs]
    if missing:
        print(f"report: {len(missing)} cells have no result (not tried in this run): {', '.join(missing)}",
              file=sys.stderr)
        return 1
    out = [HEAD.format(when=time.strftime("%Y-%m-%d %H:%M", time.gmtime()))]
    sections = (("Link faults (closed loop, the real emulator)", FLIGHT_CELLS),
                ("Hostile and broken traffic (recorded flights replayed with the traffic injected)", REPLAY_CELLS),
                ("NaN / Inf in every field the app reads (the pure control cycle)", NONFINITE_CELLS))
    n_ok = 0
    for title, group in sections:
        out.append(f"\n## {title}\n")
        out.append("| cell | task | fault | expected | measured outcome | reason / figures |")
        out.append("|---|---|---|---|---|---|")
        for c in group:
            d = docs[c.id]
            ok = d["ok"]
            n_ok += ok
            mark = "" if ok else " **FAILED**"
            reason = d["measured"].get("reason", "")
            fault = c.fault
            why = f" Why: {c.why}" if c.why else ""
            figures = _measured(d)
            problems = d["measured"].get("problems", "")
            cell_text = "; ".join(x for x in (reason, figures, problems and f"out of bounds: {problems}") if x)
            out.append(f"| {c.name} | {c.task} | {fault} | {' or '.join(c.expect)}.{why} | {d['outcome']}{mark} | "
                       f"{cell_text} |".replace("\n", " "))
    failed = [c.id for c in cells if not docs[c.id]["ok"]]
    out.append(f"\n{n_ok} of {len(cells)} cells met their expected outcome"
               + (f"; failed: {', '.join(failed)}.\n" if failed else ".\n"))
    dst.write_text("\n".join(out) + "\n")
    print(f"report: {dst} written ({len(cells)} cells, {n_ok} as expected, {len(failed)} failed)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
