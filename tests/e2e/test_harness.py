"""The harness's own checks: :meth:`Truth.lost` finds a gap in the truth record (and only a gap)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from tests.e2e.harness import Truth, TruthSample


def _truth(times: list[float]) -> Truth:
    t = Truth(SimpleNamespace(on_message=None, close=lambda: None))  # type: ignore[arg-type]
    z3 = (0.0, 0.0, 0.0)
    t.samples = [TruthSample(x, z3, z3, (1.0, 0.0, 0.0, 0.0), z3, True, False, 0, z3) for x in times]
    return t


def test_a_whole_record_with_tick_jitter_has_nothing_lost():
    # 100 Hz truth on 1 ms physics ticks: steps of 10 and 11 ms
    times = [0.0]
    for k in range(300):
        times.append(times[-1] + (0.011 if k % 7 == 0 else 0.010))
    t = _truth(times)
    assert t.lost() == 0
    t.close()


def test_a_gap_is_counted_and_close_refuses_the_record():
    times = [k * 0.004 for k in range(100)] + [k * 0.004 for k in range(150, 250)]  # samples 100..149 missing
    t = _truth(times)
    assert t.lost() == 50
    with pytest.raises(AssertionError, match="50 truth samples were lost"):
        t.close()
