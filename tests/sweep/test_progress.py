"""The sweep's progress bar (offboard.sweep.progress): counts, percentage, ETA."""

from __future__ import annotations

import io

from offboard.sweep.progress import ProgressBar


def test_the_bar_shows_cases_percent_and_an_eta():
    out = io.StringIO()
    bar = ProgressBar(200, out, width=20, every=0.0)
    t0 = bar.t0
    assert "ETA --" in bar.text(t0)
    bar.update(50)
    assert bar.text(t0 + 10.0).startswith("[#####...............] 50/200 cases  25% 10 s elapsed, ETA 30 s")
    bar.update(40, failed=2)  # never goes back
    assert "50/200" in bar.text() and "2 failed" in bar.text()
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and all("50/200" in line for line in lines)  # not a terminal: one line per update
