"""The per-clip report's figures (PNG): feet, vertical ground force, ZMP from above, tracking error.

Inputs are the plain per-frame series of `core.metrics` (`MotionSeries` of the motion before and,
when there is one, after the clean; `TrackingSeries` of the after against the before). matplotlib
is imported only here and only when a figure is drawn, so the core imports without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .contact_schedule import spans

if TYPE_CHECKING:
    from .metrics import MotionSeries, TrackingSeries

SIDES = ("left", "right")
BEFORE, AFTER = "#7f7f7f", "#1f77b4"  # reference grey, cleaned blue
CONTACT = "#2ca02c"
_ZMP_POLYGON_EVERY = 5  # frames between the support outlines drawn in the top view (they overlap)


def write_report_plots(
    out_dir: str | Path,
    before: MotionSeries,
    after: MotionSeries | None = None,
    tracking: TrackingSeries | None = None,
    title: str = "",
) -> list[Path]:
    """Write feet.png, vertical_force.png, zmp.png (and tracking.png with `tracking`) into
    `out_dir` (created); returns their paths. `title` (the clip's name) heads every figure.

    feet: per foot the lowest plate point's height [cm] and the sole's horizontal speed [m/s],
    the reference's contact spans shaded; vertical_force: the vertical ground force in body
    weights; zmp: the ZMP, the COM's ground track and the support outlines from above, flagged
    frames marked; tracking: per-frame RMS joint position [cm] and angle [deg] errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "feet.png": _feet_figure(plt, before, after),
        "vertical_force.png": _force_figure(plt, before, after),
        "zmp.png": _zmp_figure(plt, before, after),
    }
    if tracking is not None:
        figures["tracking.png"] = _tracking_figure(plt, tracking, before.fps)
    paths = []
    for name, (fig, heading) in figures.items():
        fig.suptitle(f"{title}: {heading}" if title else heading)
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _time(series: MotionSeries) -> np.ndarray:
    return np.arange(len(series.foot_height)) / series.fps


def _shade(ax, mask: np.ndarray, fps: float, color: str, label: str | None) -> None:
    """Shade the runs of True of `mask` (F,) on a time axis [s]."""
    for k, (start, end) in enumerate(spans(mask)):
        ax.axvspan(start / fps, end / fps, color=color, alpha=0.15, lw=0, label=label if k == 0 else None)


def _motions(before, after):
    yield "before", before, BEFORE
    if after is not None:
        yield "after", after, AFTER


def _feet_figure(plt, before, after):
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True, layout="constrained")
    for i, side in enumerate(SIDES):
        height, speed = axes[2 * i], axes[2 * i + 1]
        _shade(height, before.foot_down[:, i], before.fps, CONTACT, "reference contact")
        _shade(speed, before.foot_down[:, i], before.fps, CONTACT, None)
        for label, s, color in _motions(before, after):
            height.plot(_time(s), 100 * s.foot_height[:, i], color=color, lw=1.2, label=label)
            speed.plot(_time(s), s.foot_speed[:, i], color=color, lw=1.2, label=label)
        height.axhline(0.0, color="k", lw=0.8)
        height.set_ylabel(f"{side} foot\nlowest point [cm]")
        speed.set_ylabel(f"{side} sole\nspeed [m/s]")
        height.grid(alpha=0.3)
        speed.grid(alpha=0.3)
    axes[0].legend(loc="upper right", ncol=3, fontsize=8)
    axes[-1].set_xlabel("time [s]")
    return fig, "foot heights above the ground and horizontal speeds, reference contacts shaded"


def _force_figure(plt, before, after):
    fig, ax = plt.subplots(figsize=(11, 4), layout="constrained")
    _shade(ax, ~before.balance.support, before.fps, "#d62728", "no foot down (reference)")
    for label, s, color in _motions(before, after):
        t = _time(s)
        ax.plot(t, s.vertical_force / s.body_weight, color=color, lw=1.2, label=f"{label} ({s.force_source})")
        if s.force_source != "COM acceleration":  # what the motion itself asks for, to compare
            need = s.wrench.force[:, 2] / s.body_weight
            ax.plot(t, need, color=color, lw=0.8, ls=":", label=f"{label} (COM acceleration)")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="body weight")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("vertical ground force [body weights]")
    ax.set_ylim(bottom=min(-0.1, ax.get_ylim()[0]))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return fig, "vertical ground force against body weight"


def _zmp_figure(plt, before, after):
    motions = list(_motions(before, after))
    fig, axes = plt.subplots(1, len(motions), figsize=(6.5 * len(motions), 6.5), layout="constrained")
    axes = np.atleast_1d(axes)
    for ax, (label, s, color) in zip(axes, motions, strict=True):
        for f in range(0, len(s.polygons), _ZMP_POLYGON_EVERY):
            _outline(ax, s.polygons[f])
        ax.plot(*s.wrench.com[:, :2].T, color="k", lw=0.8, label="COM (ground projection)")
        inside = s.balance.support & ~s.balance.outside & ~s.balance.pull
        ax.plot(*s.zmp[inside].T, ".", color=color, ms=3, label="ZMP inside support")
        ax.plot(*s.zmp[s.balance.outside].T, "x", color="#d62728", ms=4, label="ZMP > tolerance outside")
        pct = s.balance.percentages()["zmp_out_pct"]
        ax.set_title(f"{label}: ZMP outside on {pct:.0f}% of support frames")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return fig, f"zero-moment point and support polygons (every {_ZMP_POLYGON_EVERY}th frame), from above"


def _outline(ax, points: np.ndarray) -> None:
    """Draw the convex hull of support points (K, 2) as a thin closed outline."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) == 0:
        return
    try:
        corners = points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        corners = points
    closed = np.vstack([corners, corners[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color=CONTACT, lw=0.5, alpha=0.5)


def _tracking_figure(plt, tracking, fps):
    t = np.arange(len(tracking.pos)) / fps
    fig, (pos, ang) = plt.subplots(2, 1, figsize=(11, 6), sharex=True, layout="constrained")
    pos.plot(t, 100 * tracking.pos, color="#9467bd", lw=1.2, label="world positions")
    pos.plot(t, 100 * tracking.aligned, color="#ff7f0e", lw=1.2, label="after vertical alignment (Kovar)")
    pos.plot(t, 100 * tracking.local, color="#1f77b4", lw=1.2, label="root removed")
    pos.set_ylabel("RMS joint position\nerror [cm]")
    pos.grid(alpha=0.3)
    pos.legend(loc="upper right", fontsize=8)
    ang.plot(t, np.degrees(np.sqrt(np.mean(tracking.angle**2, axis=1))), color="#8c564b", lw=1.2)
    ang.set_ylabel("RMS joint angle\nerror [deg]")
    ang.set_xlabel("time [s]")
    ang.grid(alpha=0.3)
    return fig, "tracking error of the cleaned motion against the reference, per frame"
