"""App loop figures for `make bench` (issue 4): 60 s of hover against the emulator at 250 Hz and at 1 kHz."""

from __future__ import annotations

from collections.abc import Callable


def main(emit: Callable[[str, float, str], None]) -> None:
    from tests.e2e.bench_loop import main as loop_main

    loop_main(emit, seconds=60.0)
