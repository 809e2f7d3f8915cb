"""The verification's report: a table achieved against desired, and one PNG of every step window.

The PNG (matplotlib, the ``plot`` extra) has one panel per axis fitted (roll, pitch, yaw [rad]; thrust u [m/s]
along the thrust axis) against vehicle time: the measured response, the desired body's model and the fitted one
over each window (both models from the window's own fitted initial state and the axis's offset).
"""

from __future__ import annotations

from pathlib import Path

from offboard.verification.analysis import EXIT_REFUSED, Verification

__all__ = ["plot_windows", "table"]


def table(v: Verification) -> str:
    """The report as text: one row per quantity (desired, achieved, 95 % interval, ratio and its interval)."""
    lines = []
    if v.exit_code == EXIT_REFUSED:
        lines.append("offboard verify: refused, this record cannot support a fit:")
        lines.extend(f"  - {p}" for p in v.problems)
        if not v.quantities:
            return "\n".join(lines)
        lines.append("what was fitted (no verdict):")
    tol = v.rules.tolerance
    pct = round(100 * v.rules.level)
    lines.append(f"{'quantity':10s} {'desired':>10s} {'achieved':>10s} {f'{pct} % interval':>22s} {'ratio':>7s} "
                 f"{'ratio interval':>16s}  unit")
    for q in v.quantities:
        lo, hi = q.ratio_interval
        mark = "" if q.within(tol) or v.exit_code == EXIT_REFUSED else f"   <- outside {100 * tol:g} %"
        lines.append(f"{q.name:10s} {q.desired:10.4g} {q.achieved:10.4g} {f'[{q.low:.4g}, {q.high:.4g}]':>22s} "
                     f"{q.ratio:7.3f} {f'[{lo:.3f}, {hi:.3f}]':>16s}  {q.unit}{mark}")
    for a, f in v.rotation.items():
        lines.append(f"  {a}: {len(f.windows)} windows, R^2 {f.r_squared:.4f}, rms {f.rms:.2e} rad, "
                     f"offset {f.bias:+.4f} rad")
    if v.thrust is not None:
        f = v.thrust
        lines.append(f"  thrust: {len(f.windows)} windows, R^2 {f.r_squared:.4f}, rms {f.rms:.2e} m/s, "
                     f"thrust offset {f.c - v.gravity:+.3f} m/s^2 at the windows' mean z_rho")
    for a, lp in v.loop.items():
        flown = ", ".join(f"{k} {r:.3f}" for k, r in lp["as_flown"].items())
        if a == "thrust":
            lines.append(f"  loop thrust: period {1e3 * lp['period_s']:.1f} ms, held velocity "
                         f"{1e3 * lp['velocity_age_s']:.1f} ms old on average; the continuous fit (delay left in "
                         f"the body): {flown}")
        else:
            g = lp.get("actuation_gain")
            law = lp.get("law_ratio") or {}
            gain = (f", realised/asked acceleration {g:.3f} (N ratio x it {next(iter(law.values())):.3f})"
                    if g is not None and law else "")
            ld = lp.get("lead")
            lead = (f" after the motor lead ({ld['bandwidth_rad_s']:.0f} rad/s on rotors of "
                    f"{1e3 * ld['time_constant_s']:.0f} ms, modelled)" if ld else "")
            lines.append(f"  loop {a}: period {1e3 * lp['period_s']:.1f} ms, dead time "
                         f"{1e3 * lp['dead_time_s']:.1f} ms, lag {1e3 * lp['lag_s']:.1f} ms (delay "
                         f"{1e3 * lp['delay_s']:.1f} ms){lead}{gain}; the continuous fit (delay left in the body): "
                         f"{flown}")
    lines.extend(f"  note: {n}" for n in v.notes)
    if v.exit_code != EXIT_REFUSED:
        verdict = "every ratio within" if v.exit_code == 0 else "a ratio outside"
        lines.append(f"{verdict} {100 * tol:g} % (gauge: K_P and k_T as desired; docs/verify.md)")
    return "\n".join(lines)


def plot_windows(v: Verification, path: str | Path, title: str = "") -> Path | None:
    """Write the overlay PNG; None (nothing written) without matplotlib or without a fitted axis."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    axes = [a for a in ("roll", "pitch", "yaw", "thrust") if a in v.curves]
    if not axes:
        return None
    fig, panels = plt.subplots(len(axes), 1, figsize=(11, 2.6 * len(axes)), squeeze=False)
    for ax, name in zip(panels[:, 0], axes, strict=True):
        first = True
        for t, y, fitted, want in v.curves[name].values():
            ax.plot(t, y, color="0.55", lw=0.8, label="measured" if first else None)
            ax.plot(t, want, "--", color="tab:blue", lw=1.2, label="desired body" if first else None)
            ax.plot(t, fitted, color="tab:red", lw=1.0, label="fitted body" if first else None)
            ax.axvline(t[0], color="0.85", lw=0.6)
            first = False
        ax.set_ylabel("u along thrust [m/s]" if name == "thrust" else f"{name} [rad]")
        q = [x for x in v.quantities if x.name.endswith(name) or (name == "thrust" and x.name.startswith("m_"))]
        ax.set_title(", ".join(f"{x.name} {x.achieved:.3g} ({x.ratio:.3f} of {x.desired:.3g})" for x in q),
                     fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
    panels[-1, 0].set_xlabel("vehicle time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
