"""The companion computer runs none of the simulator: no module of offboard/ imports sim/ (only the CLI dispatches)."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import offboard

ROOT = Path(__file__).resolve().parent.parent
# dispatch to sim on demand, by name, at run time (__main__ runs the command when imported)
CLI_ENTRIES = {"offboard.cli.main", "offboard.cli.__main__", "offboard.cli.demo"}


def test_no_offboard_module_imports_sim():
    names = [m.name for m in pkgutil.walk_packages(offboard.__path__, "offboard.") if m.name not in CLI_ENTRIES]
    code = (
        "import sys, importlib\n"
        f"for n in {names!r}:\n"
        "    importlib.import_module(n)\n"
        "bad = sorted(m for m in sys.modules if m == 'sim' or m.startswith('sim.'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"offboard library code imported {out.stdout.strip()}"
    assert len(names) > 10


def test_cli_imports_no_sim_until_asked():
    code = "import sys, offboard.cli.main; print(any(m == 'sim' or m.startswith('sim.') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    importlib.import_module("offboard.cli.main")
