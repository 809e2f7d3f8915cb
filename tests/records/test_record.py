"""CycleRecord.csv_line (offboard/records/record.py): byte for byte the line of its row as csv.writer writes it."""

from __future__ import annotations

import csv
import io
import math

from hypothesis import given
from hypothesis import strategies as st

from offboard.records.log import _csv_line
from offboard.records.record import CSV_COLUMNS, CycleRecord

_f = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e-300, 123456789.0]))
_v3 = st.tuples(_f, _f, _f)
_v4 = st.tuples(_f, _f, _f, _f)
_text = st.one_of(st.sampled_from(["", "hover", "climb", "K_P=2,2,3", 'say "x"', "a\r\nb"]), st.text(max_size=8))


def _writer_line(row: list) -> str:
    """The csv module's own line for a row (floats "%.6g", None empty): what the log must hold."""
    buf = io.StringIO()
    csv.writer(buf).writerow(["%.6g" % c if isinstance(c, float) else "" if c is None else str(c)  # noqa: UP031
                              for c in row])
    return buf.getvalue()


@st.composite
def _records(draw) -> CycleRecord:
    obs = draw(st.one_of(st.none(), st.tuples(_f, _f, _f, _f, _f, _f, st.booleans(), st.booleans())))
    ft = draw(st.one_of(st.none(), st.tuples(_v3, _v3)))
    return CycleRecord(
        draw(_f), draw(_text), draw(_v3), draw(_v3), draw(_v3), draw(_v3), draw(_v3), draw(_v3), draw(_v4),
        draw(_v3), draw(_v3), draw(_f), draw(_v3), draw(_v4), draw(st.booleans()), draw(_f), draw(_f), draw(_f),
        draw(_f), draw(_f), draw(_f), draw(_f), draw(st.booleans()), obs, ft, draw(_text))


@given(rec=_records())
def test_csv_line_is_the_rows_line(rec):
    line = rec.csv_line()
    assert line == _csv_line(rec.row()) == _writer_line(rec.row())
    assert next(csv.reader(io.StringIO(line))).__len__() == len(CSV_COLUMNS)


def test_a_cell_that_is_not_a_number_takes_the_rows_path():
    z3 = (0.0, 0.0, 0.0)
    rec = CycleRecord(1.0, "hover", z3, z3, z3, z3, z3, z3, (0.0, 0.0, 0.0, 0.0), z3, z3, 1.5, z3,
                      (0.1, 0.2, 0.3, 0.4), False, 1.0, 0.5, 0.5, 0.0, 0.0, 0.0, math.nan, False, None, None, "")
    rec.latency_ms = None  # type: ignore[assignment]  # an empty cell, as the row writes None
    assert rec.csv_line() == _writer_line(rec.row())
    assert ",nan," not in rec.csv_line()
