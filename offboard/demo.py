"""``offboard demo`` (the README's ``make demo``): run the paper's four experiments and write their figures.

This is a CLI entry, not library code: it dispatches to the simulator package :mod:`sim`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

SCENARIOS = ("fig3", "fig4", "fig6", "fig7")


def main(argv: Sequence[str] | None = None) -> int:
    """Run each scenario into ``--out`` (default ``out/demo``); returns 0 when all succeeded."""
    p = argparse.ArgumentParser(prog="offboard demo", description=__doc__)
    p.add_argument("--out", default="out/demo", help="folder for the figures and JSON metrics (default out/demo)")
    args = p.parse_args(list(argv) if argv is not None else None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = importlib.import_module("sim.scenarios")
    failed = []
    for name in SCENARIOS:
        print(f"== scenario {name}", flush=True)
        rc = scenarios.main([name, "--out", str(out)])
        if rc:
            failed.append(name)
    print(f"figures in {out.resolve()}" + (f"; FAILED: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
