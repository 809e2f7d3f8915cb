"""The control cycle's arithmetic calls no BLAS or LAPACK: its setpoints do not depend on the CPU's BLAS kernel.

numpy hands ``@``, ``np.dot`` and ``np.linalg`` to OpenBLAS, whose kernel is chosen per CPU (``OPENBLAS_CORETYPE``)
and sums in its own order, so a bit-for-bit oracle across them tests the machine, not the code (issue 23). The
modules below run in every control cycle; outside their constructors (where a matrix is computed once) they must
use plain floats (:mod:`offboard.physics.smallmat`). A static check of their source: it cannot see a BLAS call
made through a helper of another module, which is what the golden replays under several kernels are for
(docs: tests/golden/test_golden.py, BLAS_ROUNDED).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PER_CYCLE = ["offboard/output/actuator.py", "offboard/output/adapters.py", "offboard/output/motor_lead.py",
             "offboard/output/rates.py", "offboard/output/thrust.py", "offboard/physics/idapbc.py",
             "offboard/physics/observer.py", "offboard/physics/rotations.py", "offboard/physics/smallmat.py",
             "offboard/telemetry/motors.py", "offboard/telemetry/wrench.py", "offboard/flight/cycle.py"]
ONCE = {"__init__", "__post_init__", "set_desired"}  # run at construction or on a parameter change, not per cycle
BLAS = {"dot", "matmul", "vdot", "inner", "outer", "tensordot", "einsum", "cross", "linalg"}


def _blas_uses(tree: ast.AST) -> list[tuple[str, int, str]]:
    found: list[tuple[str, int, str]] = []

    def visit(node: ast.AST, func: str) -> None:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            func = node.name
        if func not in ONCE:
            if isinstance(node, ast.BinOp | ast.AugAssign) and isinstance(node.op, ast.MatMult):
                found.append((func, node.lineno, "@"))
            if isinstance(node, ast.Attribute) and node.attr in BLAS:  # np.dot, np.linalg, numpy.einsum …
                found.append((func, node.lineno, ast.unparse(node)))
        for child in ast.iter_child_nodes(node):
            visit(child, func)

    visit(tree, "<module>")
    return found


@pytest.mark.parametrize("rel", PER_CYCLE)
def test_a_per_cycle_module_calls_no_blas(rel):
    found = _blas_uses(ast.parse((ROOT / rel).read_text(encoding="utf-8")))
    assert not found, f"{rel}: BLAS/LAPACK outside a constructor (use offboard.physics.smallmat): {found}"


def test_the_check_sees_a_blas_call():
    code = "def step(a, b):\n    return a @ b, np.linalg.inv(a), np.dot(a, b)\ndef __init__(s, a):\n    s.m = a @ a\n"
    assert [(f, kind) for f, _, kind in _blas_uses(ast.parse(code))] == [
        ("step", "@"), ("step", "np.linalg"), ("step", "np.dot")]
