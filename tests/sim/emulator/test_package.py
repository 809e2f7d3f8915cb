"""sim/emulator/ as a package: no import circle among its modules, and the command-line entry points."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PKG = ROOT / "sim" / "emulator"


def _imports() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in PKG.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        mod = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):  # TYPE_CHECKING imports count too: a circle is a circle
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("sim.emulator"):
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("sim.emulator"))
        graph[mod] = deps
    return graph


def test_no_module_of_the_package_imports_itself_back() -> None:
    graph = _imports()
    assert "sim.emulator.core" in graph and "sim.emulator.mavlink.protocol" in graph
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(mod: str, stack: list[str]) -> None:
        state[mod] = 1
        stack.append(mod)
        for dep in sorted(graph.get(mod, ())):
            if state.get(dep) == 1:
                cycles.append([*stack[stack.index(dep):], dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[mod] = 2

    for mod in sorted(graph):
        if mod not in state:
            visit(mod, [])
    assert not cycles, f"import circles: {cycles}"
    assert graph["sim.emulator.core"] <= {"sim.emulator.config", "sim.emulator.defs", "sim.emulator.world"}, (
        "the core imports no link side")


def test_python_m_sim_emulator_is_python_m_sim() -> None:
    out = [subprocess.run([sys.executable, "-m", mod, "--help"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60, check=True).stdout for mod in ("sim", "sim.emulator")]
    assert out[0] == out[1] and "--lockstep" in out[0]
