"""The results table of a sweep: one row per case, CSV (and Parquet when pyarrow is installed), resumable.

Columns, in order: ``key`` (the case's hash), ``index`` (its place in the design, from 1), ``status`` (``ok``,
``error``: it ran and failed, ``invalid``: refused before running), ``error``, the swept inputs (by path),
``seed``, the metrics (the names the runner reports), ``notes``, ``wall_s`` [s], ``kind`` (e.g.
``scenario:fig6``), ``version``, ``git_commit``, ``inputs_json`` (the case's whole resolved inputs document,
canonical JSON).

Beside it ``sweep.json`` lists the kind, version, commit, the swept inputs and the metrics (the columns of each).
The table is rewritten whole (to a temporary file, then renamed) after every finished task, so an interrupted
sweep leaves a valid table; :meth:`ResultTable.open` reads it back and refuses one of another kind or version.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from offboard.sweep.case import CaseOutcome, SweepCase
from offboard.sweep.document import canonical_json

__all__ = ["CSV_NAME", "META_NAME", "PARQUET_NAME", "ResultTable", "SweepError", "parse_cell"]

CSV_NAME = "results.csv"
PARQUET_NAME = "results.parquet"
META_NAME = "sweep.json"
_HEAD = ("key", "index", "status", "error")
_TAIL = ("notes", "wall_s", "kind", "version", "git_commit", "inputs_json")


class SweepError(RuntimeError):
    """The sweep cannot go on (a table of another sweep in the output directory, a cluster of another version,
    a design too large without ``--yes``); the message says what to do."""


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, list | tuple | dict):
        return json.dumps(v)
    return str(v)


def parse_cell(text: str) -> Any:
    """A CSV cell back as a value: int, float, bool, None (empty), JSON array, or the text."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    if text[:1] == "[":
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    return text


class ResultTable:
    """Rows of one sweep, by case key.

    Parameters
    ----------
    out_dir : Path
        Where ``results.csv`` (and ``results.parquet``) are written.
    kind, version, commit : str
        Of this sweep (written in every row; a table of another kind or version is refused by :meth:`open`).
    inputs : sequence of str
        The swept paths (their columns, in this order).
    """

    def __init__(self, out_dir: Path, kind: str, version: str, commit: str, inputs: Sequence[str]) -> None:
        self.out_dir = Path(out_dir)
        self.kind, self.version, self.commit = kind, version, commit
        self.inputs = list(inputs)
        self.metrics: list[str] = []
        self.rows: dict[str, dict[str, str]] = {}

    @property
    def csv_path(self) -> Path:
        return self.out_dir / CSV_NAME

    @classmethod
    def open(cls, out_dir: Path, kind: str, version: str, commit: str, inputs: Sequence[str]) -> ResultTable:
        """The table in ``out_dir`` (empty if there is none yet), its rows kept for resuming.

        Raises
        ------
        SweepError
            If ``out_dir/results.csv`` holds a sweep of another kind (scenario) or another package version.
        """
        table = cls(out_dir, kind, version, commit, inputs)
        path = table.csv_path
        if not path.exists():
            return table
        try:
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                fields = list(reader.fieldnames or [])
                rows = list(reader)
        except (OSError, csv.Error, UnicodeDecodeError) as exc:
            raise SweepError(f"cannot read the table {path} to resume it ({exc}): give another --out") from None
        if not set(_HEAD + _TAIL) <= set(fields):
            raise SweepError(f"{path} is not a sweep table (columns {fields[:6]}...): give another --out")
        for r in rows:
            if r["kind"] != kind:
                raise SweepError(f"{path} holds a sweep of {r['kind']}, not {kind}: give another --out (or delete "
                                 "the table)")
            if r["version"] != version:
                raise SweepError(f"{path} was made by version {r['version']} of idapbc-offboard, this is {version}: "
                                 "its cases would not be this version's; give another --out")
        meta = table._read_meta()
        old_inputs = [f for f in meta.get("inputs", []) if f in fields]
        table.inputs = old_inputs + [p for p in inputs if p not in old_inputs]
        known = set(_HEAD + _TAIL) | {"seed"} | set(table.inputs)
        table.metrics = [f for f in fields if f not in known]
        table.rows = {r["key"]: r for r in rows}
        return table

    @property
    def meta_path(self) -> Path:
        return self.out_dir / META_NAME

    def _read_meta(self) -> dict[str, Any]:
        try:
            doc = json.loads(self.meta_path.read_text())
        except (OSError, json.JSONDecodeError):
            return {}
        return doc if isinstance(doc, dict) else {}

    def done(self, key: str, retry_failed: bool = False) -> bool:
        """True when the case ran (``ok``, or ``error`` unless ``retry_failed``): a resumed sweep does not run it
        again."""
        r = self.rows.get(key)
        return r is not None and r["status"] in (("ok",) if retry_failed else ("ok", "error"))

    def add(self, case: SweepCase, outcome: CaseOutcome | None, invalid: str | None = None) -> None:
        """Record a case: its outcome, or (``outcome`` None) the reason it was refused before running."""
        row: dict[str, str] = {"key": case.key, "index": str(case.index)}
        if outcome is None:
            row.update(status="invalid", error=invalid or "", notes="", wall_s="")
        else:
            row.update(status=outcome.status, error=outcome.error, notes=" | ".join(outcome.notes),
                       wall_s=f"{outcome.wall_s:.4g}")
            for name, v in outcome.metrics.items():
                if name not in self.metrics:
                    self.metrics.append(name)
                row[name] = _cell(v)
        for p in self.inputs:
            if p in case.values:
                row[p] = _cell(case.values[p])
        row.update(seed=str(case.seed), kind=self.kind, version=self.version, git_commit=self.commit,
                   inputs_json=canonical_json(case.doc))
        self.rows[case.key] = row

    @property
    def columns(self) -> list[str]:
        return [*_HEAD, *self.inputs, "seed", *self.metrics, *_TAIL]

    def ordered(self) -> list[dict[str, str]]:
        """Rows by design index."""
        return sorted(self.rows.values(), key=lambda r: int(r["index"]))

    def write(self) -> Path:
        """Write ``results.csv`` (atomically) and, when pyarrow is installed, ``results.parquet``."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.csv_path.with_name(CSV_NAME + ".tmp")
        cols = self.columns
        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            for r in self.ordered():
                w.writerow({c: r.get(c, "") for c in cols})
        os.replace(tmp, self.csv_path)
        meta = {"kind": self.kind, "version": self.version, "git_commit": self.commit, "inputs": self.inputs,
                "metrics": self.metrics, "columns": cols}
        self.meta_path.write_text(json.dumps(meta, indent=1) + "\n")
        self._write_parquet(cols)
        return self.csv_path

    def _write_parquet(self, cols: list[str]) -> None:
        try:
            import pyarrow as pa  # optional: Parquet only when it is installed
            import pyarrow.parquet as pq
        except ImportError:
            return
        data: dict[str, list[Any]] = {c: [] for c in cols}
        for r in self.ordered():
            for c in cols:
                data[c].append(parse_cell(r.get(c, "")) if c not in ("key", "error", "notes", "inputs_json",
                                                                    "git_commit", "version") else r.get(c, ""))
        arrays = {}
        for c, vals in data.items():
            try:
                arrays[c] = pa.array(vals)
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                arrays[c] = pa.array([_cell(v) for v in vals])
        pq.write_table(pa.table(arrays), self.out_dir / PARQUET_NAME)

    def values(self, column: str, rows: Iterable[dict[str, str]] | None = None) -> list[Any]:
        """A column's values parsed (:func:`parse_cell`), in design order."""
        return [parse_cell(r.get(column, "")) for r in (self.ordered() if rows is None else rows)]
