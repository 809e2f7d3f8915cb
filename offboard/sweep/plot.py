"""Plots of one metric of a sweep table (``offboard sweep ... --plot METRIC``; needs the ``plot`` extra).

* a grid over two or more numeric inputs: a heat map over the first two (mean over the others, said in the title);
  cases that failed or were refused, and metrics without a value (null), are grey and counted in the title;
* one numeric input: the metric against it (a line per value of a second, non-numeric or short, input);
* a random design: the first two inputs as a scatter coloured by the metric.

Log-spaced inputs (``log:A:B:N``) get log axes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from offboard.sweep.design import Axis
from offboard.sweep.table import ResultTable

__all__ = ["plot_metric"]


def _num(v: Any) -> float:
    if isinstance(v, bool) or v is None:
        return math.nan if v is None else float(v)
    if isinstance(v, int | float):
        return float(v)
    return math.nan


def _label(path: str, units: Mapping[str, str]) -> str:
    return f"{path} [{units[path]}]" if path in units else path


def plot_metric(table: ResultTable, metric: str, axes: Sequence[Axis], path: Path, *, random: bool,
                title: str = "", docs: Mapping[str, str] | None = None, units: Mapping[str, str] | None = None,
                ) -> Path:
    """Write the plot of ``metric`` to ``path`` (PNG) and return it.

    Raises
    ------
    ValueError
        If ``metric`` is not a column of the table (the message lists them) or no input is numeric.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = units or {}
    if metric not in table.metrics:
        raise ValueError(f"--plot {metric}: not a metric of this sweep; its metrics: {', '.join(table.metrics)}")
    rows = [r for r in table.ordered() if any(a.path in r for a in axes)]
    ok = [r["status"] == "ok" for r in rows]
    z = np.array([_num(v) if good else math.nan for v, good in zip(table.values(metric, rows), ok, strict=True)])
    failed = ok.count(False)
    nulls = int(np.sum(~np.isfinite(z))) - failed  # ran, and the metric has no value (e.g. never settled)
    unit = _unit(docs.get(metric, "") if docs else "")
    zlabel = f"{metric} [{unit}]" if unit else metric
    numeric = [a for a in axes if all(isinstance(v, int | float) and not isinstance(v, bool)
                                      for v in table.values(a.path, rows))]
    if not numeric:
        raise ValueError("--plot needs at least one numeric swept input")
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    head = title or metric
    if random:
        x = np.array([_num(v) for v in table.values(numeric[0].path, rows)])
        if len(numeric) >= 2:
            y = np.array([_num(v) for v in table.values(numeric[1].path, rows)])
            sc = ax.scatter(x, y, c=z, cmap="viridis", s=18)
            ax.scatter(x[~np.isfinite(z)], y[~np.isfinite(z)], marker="x", color="0.5", s=18,
                       label="failed / refused")
            fig.colorbar(sc, ax=ax, label=zlabel)
            ax.set_ylabel(_label(numeric[1].path, units))
            if numeric[1].log:
                _log(ax.yaxis, ax.set_yscale)
        else:
            ax.plot(x, z, "o", ms=3)
            ax.set_ylabel(zlabel)
        ax.set_xlabel(_label(numeric[0].path, units))
        if numeric[0].log:
            _log(ax.xaxis, ax.set_xscale)
    elif len(numeric) >= 2:
        a0, a1 = numeric[0], numeric[1]
        xs = sorted({_num(v) for v in table.values(a0.path, rows)})
        ys = sorted({_num(v) for v in table.values(a1.path, rows)})
        acc = np.zeros((len(ys), len(xs)))
        cnt = np.zeros((len(ys), len(xs)))
        xi = {v: i for i, v in enumerate(xs)}
        yi = {v: i for i, v in enumerate(ys)}
        for xv, yv, zv in zip(table.values(a0.path, rows), table.values(a1.path, rows), z, strict=True):
            i, j = yi[_num(yv)], xi[_num(xv)]
            acc[i, j] += zv
            cnt[i, j] += 1
        with np.errstate(invalid="ignore"):
            grid = acc / cnt
        ax.set_facecolor("0.85")  # cells without a value show grey
        mesh = ax.pcolormesh(_edges(xs, a0.log), _edges(ys, a1.log), np.ma.masked_invalid(grid), cmap="viridis",
                             shading="flat")
        fig.colorbar(mesh, ax=ax, label=zlabel)
        ax.set_xlabel(_label(a0.path, units))
        ax.set_ylabel(_label(a1.path, units))
        if a0.log:
            _log(ax.xaxis, ax.set_xscale)
        if a1.log:
            _log(ax.yaxis, ax.set_yscale)
        if len(axes) > 2:
            head += f" (mean over {', '.join(a.path for a in axes if a not in (a0, a1))})"
    else:
        a0 = numeric[0]
        others = [a for a in axes if a is not a0]
        x = np.array([_num(v) for v in table.values(a0.path, rows)])
        if others:
            groups = table.values(others[0].path, rows)
            for g in dict.fromkeys(map(str, groups)):
                sel = np.array([str(v) == g for v in groups])
                order = np.argsort(x[sel])
                ax.plot(x[sel][order], z[sel][order], "o-", ms=3, label=f"{others[0].path} = {g}")
            ax.legend(fontsize=8)
        else:
            order = np.argsort(x)
            ax.plot(x[order], z[order], "o-", ms=3)
        ax.set_xlabel(_label(a0.path, units))
        ax.set_ylabel(zlabel)
        if a0.log:
            _log(ax.xaxis, ax.set_xscale)
    if failed:
        head += f"; {failed} failed or refused (grey)"
    if nulls:
        head += f"; {nulls} without a value (null, grey)"
    ax.set_title(head, fontsize=9)
    if docs and metric in docs:
        fig.text(0.01, 0.01, f"{metric}: {docs[metric]}"[:160], fontsize=6, color="0.3")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _unit(doc: str) -> str:
    """The first ``[unit]`` of a metric's definition ('' if none)."""
    m = re.search(r"\[([^\]]+)\]", doc)
    return m.group(1) if m else ""


def _log(axis: Any, set_scale: Any) -> None:
    """A log axis labelled 0.2, 0.3, 0.5, 1, 2, 3, 5 ... (plain numbers, no overlapping powers of ten)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    set_scale("log")
    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _edges(vals: Sequence[float], log: bool) -> np.ndarray:
    """Cell edges around sorted centres (geometric midpoints on a log axis)."""
    v = np.asarray(vals, dtype=float)
    if len(v) == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if log else np.array([v[0] - 0.5, v[0] + 0.5])
    if log:
        lv = np.log(v)
        mid = (lv[1:] + lv[:-1]) / 2
        return np.exp(np.concatenate(([lv[0] - (mid[0] - lv[0])], mid, [lv[-1] + (lv[-1] - mid[-1])])))
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate(([v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]))
