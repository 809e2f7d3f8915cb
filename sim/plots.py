"""Figures laid out like the paper's (Figs. 3, 4, 6, 7), drawn with matplotlib's Agg backend.

Importing this module raises :class:`ImportError` when matplotlib is missing (the ``plot`` extra);
:func:`sim.scenarios.main` then prints the JSON without a figure.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.axes_grid1.inset_locator import inset_axes

if TYPE_CHECKING:
    from sim.scenarios import CaseResult, Scenario

__all__ = ["plot_contact", "plot_fall", "plot_impulse", "plot_scenario"]

_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
           "tab:cyan", "tab:gray")


def _colors(n: int) -> list[str]:
    """One colour per case (cycled when there are more cases than colours)."""
    return [_COLORS[i % len(_COLORS)] for i in range(n)]


def _case_style(r: CaseResult) -> str:
    """Solid for a case whose controller knows the external wrench (the paper's), dashed when it does not."""
    return "-" if r.params.get("known_wrench", True) else "--"


def _layout(fig: plt.Figure) -> None:
    with warnings.catch_warnings():  # insets are not tight_layout-aware; the result is still right
        warnings.simplefilter("ignore", UserWarning)
        fig.tight_layout()


def _gravity_arrow(ax: plt.Axes, down_is_up_on_plot: bool, x: float = 0.03, y: float = 0.5) -> None:
    """Mark the direction of gravity (the paper's figures do): an arrow labelled g, in axes coordinates."""
    y0, y1 = (y + 0.1, y - 0.1) if not down_is_up_on_plot else (y - 0.1, y + 0.1)
    ax.annotate("", xy=(x, y1), xytext=(x, y0), xycoords="axes fraction", arrowprops={"arrowstyle": "->", "lw": 1.5})
    ax.text(x + 0.015, y, "g", transform=ax.transAxes, va="center")


def plot_fall(scn: Scenario, results: Sequence[CaseResult], path: Path) -> Path:
    """Fig. 3: height q3 (NED z, gravity pointing up the plot) and thrust vs time, each with a 0.08 s inset."""
    fig, (ax_z, ax_f) = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax in (ax_z, ax_f):
        ax.grid(alpha=0.3)
    ins_z = inset_axes(ax_z, width="40%", height="35%", loc="upper left", borderpad=1.5,
                       bbox_to_anchor=(0.08, 0.0, 1.0, 1.0), bbox_transform=ax_z.transAxes)
    ins_f = inset_axes(ax_f, width="40%", height="35%", loc="lower right", borderpad=2.2)
    for r, c in zip(results, _colors(len(results)), strict=True):
        s = r.series
        t = s.t - s.t[0]
        ax_z.plot(t, s.position[:, 2], color=c, label=r.label)
        ax_f.plot(t, s.thrust, color=c, label=r.label)
        m = t <= 0.08
        ins_z.plot(t[m], s.position[m, 2], color=c)
        ins_f.plot(t[m], s.thrust[m], color=c)
    ax_z.set(xlabel="t [s]", ylabel="q3 = z (NED) [m]", title="position along z_w")
    ax_f.set(xlabel="t [s]", ylabel="thrust rho [N]", title="thrust applied by the controller")
    _gravity_arrow(ax_z, down_is_up_on_plot=True, x=0.9, y=0.2)
    for ins in (ins_z, ins_f):
        ins.set_title("first 0.08 s", fontsize=8)
        ins.tick_params(labelsize=7)
    ax_f.legend(loc="center left", bbox_to_anchor=(0.08, 0.5), fontsize=8)
    fig.suptitle(scn.title)
    _layout(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_impulse(scn: Scenario, results: Sequence[CaseResult], path: Path) -> Path:
    """Fig. 4: roll φ (with a zoom on the response), the body torque τ̄ and the generalised input τ vs time.

    τ̄ [N m] (what the rigid body receives) is about −τ_e for every N because J ≪ N; the paper's "smaller
    inertia requires higher torques" shows in τ [rad/s²] of (40), whose (N⁻¹ − I) τ_e term grows as N shrinks.
    The pulse is shaded.
    """
    fig, (ax_a, ax_t, ax_g) = plt.subplots(1, 3, figsize=(16, 4.4))
    for ax in (ax_a, ax_t, ax_g):
        ax.grid(alpha=0.3)
        for p in scn.pulses:
            ax.axvspan(p.start, p.start + p.duration, color="0.9", zorder=0)
    ins = inset_axes(ax_a, width="38%", height="38%", loc="upper right", borderpad=1.5)
    for r, c in zip(results, _colors(len(results)), strict=True):
        s = r.series
        ax_a.plot(s.t, s.euler[:, 0], color=c, label=f"phi, {r.label}")
        ax_a.plot(s.t, s.euler[:, 1], color=c, ls=":", lw=0.8)
        ax_a.plot(s.t, s.euler[:, 2], color=c, ls="--", lw=0.8)
        ax_t.plot(s.t, s.torque[:, 0], color=c, label=f"tau_x, {r.label}")
        ax_t.plot(s.t, s.torque[:, 1], color=c, ls=":", lw=0.8)
        ax_t.plot(s.t, s.torque[:, 2], color=c, ls="--", lw=0.8)
        ax_g.plot(s.t, s.tau[:, 0], color=c, label=f"tau_x, {r.label}")
        ax_g.plot(s.t, s.tau[:, 1], color=c, ls=":", lw=0.8)
        ax_g.plot(s.t, s.tau[:, 2], color=c, ls="--", lw=0.8)
        p0 = scn.pulses[0]
        m = (s.t >= p0.start) & (s.t <= p0.start + 2.5 * p0.duration)
        ins.plot(s.t[m], s.euler[m, 0], color=c)
    ins.set_title("phi around the impulse", fontsize=8)
    ins.tick_params(labelsize=7)
    ax_a.set(xlabel="t [s]", ylabel="angle [rad]", title="orientation (phi solid; theta, psi dotted/dashed)")
    ax_t.set(xlabel="t [s]", ylabel="body torque tau_bar [N m]",
             title="body torque applied by the controller (FRD)")
    ax_g.set(xlabel="t [s]", ylabel="generalised input tau [rad/s^2]",
             title="generalised input tau of (40), before (8)")
    ax_a.legend(loc="lower right", fontsize=8)
    ax_t.legend(loc="lower right", fontsize=8)
    ax_g.legend(loc="lower right", fontsize=8)
    fig.suptitle(scn.title)
    _layout(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_contact(scn: Scenario, results: Sequence[CaseResult], path: Path) -> Path:
    """Figs. 6/7: tool-tip z with the ceiling (proxy, black dashed), pitch θ, contact force and thrust vs time.

    For a rough ceiling a row of two zoom windows shows the tip at the bulge and at the dent. Cases whose
    controller is not told the contact wrench are dashed. The thrust panel marks what the vehicle's rotors give
    (the scenarios' actuator is ideal and does not enforce it).
    """
    ceiling = scn.contact.ceiling if scn.contact is not None else None
    rough = ceiling is not None and hasattr(ceiling, "bulge_x")
    fig = plt.figure(figsize=(9, 13.5 if rough else 11.5))
    ratios = [3, 1.8, 2, 2, 1.6] if rough else [3, 2, 2, 1.6]
    gs = fig.add_gridspec(len(ratios), 2, height_ratios=ratios)
    ax_z = fig.add_subplot(gs[0, :])
    row = 1
    zooms = []
    if rough:
        zooms = [(fig.add_subplot(gs[1, 0]), ceiling.bulge_x, "bulge"), (fig.add_subplot(gs[1, 1]), ceiling.dent_x,
                                                                        "dent")]
        row = 2
    ax_p = fig.add_subplot(gs[row, :], sharex=ax_z)
    ax_f = fig.add_subplot(gs[row + 1, :], sharex=ax_z)
    ax_r = fig.add_subplot(gs[row + 2, :], sharex=ax_z)
    for ax in (ax_z, ax_p, ax_f, ax_r, *(a for a, _, _ in zooms)):
        ax.grid(alpha=0.3)
    for r, c in zip(results, _colors(len(results)), strict=True):
        s, k = r.series, r.contact
        assert k is not None
        ls = _case_style(r)
        ax_z.plot(s.t, k["tip_z"], color=c, ls=ls, label=f"tip z, {r.label}")
        if rough:
            ax_z.plot(s.t, k["surface_z"], color=c, ls="--", lw=0.6, alpha=0.6)
        ax_p.plot(s.t, s.euler[:, 1], color=c, ls=ls, label=r.label)
        ax_f.plot(s.t, k["force_z"], color=c, ls=ls, label=f"f_z, {r.label}")
        ax_f.plot(s.t, k["force_x"], color=c, ls=":", lw=0.8)
        ax_r.plot(s.t, s.thrust, color=c, ls=ls, lw=1.0)
        for ax, cx, _ in zooms:
            m = np.abs(k["tip_x"] - cx) < 2.0 * ceiling.half_width
            ax.plot(k["tip_x"][m], k["tip_z"][m], color=c, ls=ls)
    first = results[0]
    k0 = first.contact
    assert k0 is not None
    ax_z.plot(first.series.t, k0["surface_z"], color="k", ls="--", lw=1.0,
              label="ceiling p_z under the tip" + (f" ({first.label}; coloured: the others)" if rough else ""))
    for ax, cx, name in zooms:
        xs = np.linspace(cx - 2.0 * ceiling.half_width, cx + 2.0 * ceiling.half_width, 200)
        ax.plot(xs, [ceiling(float(x)) for x in xs], color="k", ls="--", lw=1.0)
        ax.invert_yaxis()
        ax.set(xlabel="tip x [m]", ylabel="z [m]", title=f"{name} (tip path vs surface)")
        ax.tick_params(labelsize=7)
    # Keep the view on the contact: a case that leaves the ceiling for good (wrench unknown) would squash it.
    surf = np.concatenate([r.contact["surface_z"] for r in results if r.contact is not None])
    tips = np.concatenate([r.contact["tip_z"] for r in results if r.contact is not None])
    top, bottom = min(float(surf.min()), float(tips.min())) - 0.005, float(surf.max()) + 0.06
    clipped = bool(tips.max() > bottom)
    if not clipped:
        bottom = float(tips.max()) + 0.005
    ax_z.set_ylim(bottom, top)  # NED: up is -z; inverted so the ceiling is drawn above the tip like the paper
    _gravity_arrow(ax_z, down_is_up_on_plot=False, x=0.02, y=0.3)
    unknown = any(not r.params.get("known_wrench", True) for r in results)
    ax_z.set(ylabel="z (NED, up is -z) [m]", title="tool-tip height t_z and ceiling (proxy) p_z"
             + ("\ndashed: contact wrench unknown to the controller" if unknown else "")
             + ("; cases that leave the ceiling run off the plot" if clipped else ""))
    ax_p.set(ylabel="pitch theta [rad]")
    ax_f.set(ylabel="contact force [N]", title="contact force on the tip (f_z, f_x dotted)")
    if np.isfinite(scn.thrust_limit):
        ax_r.axhline(scn.thrust_limit, color="k", ls="--", lw=1.0,
                     label=f"vehicle rotors' limit {scn.thrust_limit:g} N (not enforced: ideal actuator)")
        ax_r.legend(loc="upper right", fontsize=7)
    ax_r.set(xlabel="t [s]", ylabel="thrust rho [N]", title="thrust applied by the controller")
    ax_z.legend(loc="lower right", fontsize=7)
    ax_p.legend(loc="upper right", fontsize=8)
    fig.suptitle(scn.title)
    _layout(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_scenario(scn: Scenario, results: Sequence[CaseResult], path: Path) -> Path:
    """The figure of a scenario's kind, written to ``path`` (PNG); returns the path."""
    path = Path(path)
    if scn.kind == "fall":
        return plot_fall(scn, results, path)
    if scn.kind == "impulse":
        return plot_impulse(scn, results, path)
    return plot_contact(scn, results, path)
