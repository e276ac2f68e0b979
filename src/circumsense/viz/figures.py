"""PNG figures of a run: the map (paper Fig. 7b) and the readings and gaps over time.

matplotlib is imported inside each function with the Agg backend, so importing
this module is cheap and no display is needed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from circumsense.config import Config
from circumsense.messages import ZONE_COLORS, FloatArray, MapUpdate, Zone


class TimelineRow(NamedTuple):
    """One frame of :attr:`circumsense.apps.evaluation.Evaluator.timeline`, per unit (shape (n_units,) each)."""

    t_s: float
    raw_counts: FloatArray
    filtered_counts: FloatArray
    gap_mm: FloatArray  #: the point estimate, on calibration conditions
    gap_min_mm: FloatArray  #: the gap interval the zones are decided from (NaN: unknown)
    gap_max_mm: FloatArray
    true_gap_mm: FloatArray
    zones: np.ndarray


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rgb(zone: int) -> tuple[float, float, float]:
    r, g, b = ZONE_COLORS[Zone(int(zone))]
    return (r / 255, g / 255, b / 255)


def _plane_patch(p: FloatArray, n: FloatArray, half_mm: float) -> FloatArray:
    """Corners (4, 3) of a square of side 2 half_mm through p with normal n."""
    a = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(a) < 1e-6:
        a = np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    return np.array([p + half_mm * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def plot_map(path: str | Path, config: Config, update: MapUpdate, backbone_world_mm: FloatArray,
             T_world_disks: FloatArray, history_world_mm: FloatArray | None = None,
             title: str | None = None) -> Path:
    """The robot and its obstacle map at one instant (backbone, disks, rays, obstacle points and planes).

    Parameters
    ----------
    backbone_world_mm : ndarray, shape (n, 3)
        Backbone points, base to tip.
    T_world_disks : ndarray, shape (n_disks, 4, 4)
        Every disk's pose (drawn as circles of the ring's sleeve diameter).
    history_world_mm : ndarray, shape (m, 3), optional
        Remembered obstacle points (drawn small and faint).
    """
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(12, 6), dpi=110)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    radius = config.rings[0].sleeve_diameter_mm / 2
    ax.plot(*backbone_world_mm.T, color="0.2", lw=2.5, label="backbone")
    circle = np.linspace(0, 2 * np.pi, 40)
    ring_local = np.stack([radius * np.cos(circle), radius * np.sin(circle), np.zeros_like(circle),
                           np.ones_like(circle)])
    for T in T_world_disks:
        c = T @ ring_local
        ax.plot(c[0], c[1], c[2], color="0.55", lw=0.8)
    p, o = update.p_world_sensor_mm, update.o_world_sensor
    far = config.ranging.max_distance_mm
    if history_world_mm is not None and len(history_world_mm):
        ax.scatter(*history_world_mm.T, s=2, color="0.6", alpha=0.3, label="remembered points")
    for i in range(update.n_units):
        color = _rgb(update.zones[i])
        gap = update.gap_mm[i] if np.isfinite(update.gap_mm[i]) else far
        end = p[i] + gap * o[i]
        ax.plot(*np.stack([p[i], end]).T, color=color, lw=1.5)
        ax.scatter(*p[i], color=color, s=25, edgecolor="k", linewidth=0.5)
        if np.isfinite(update.p_world_obstacle_mm[i, 0]):
            q = update.p_world_obstacle_mm[i]
            ax.scatter(*q, color=color, s=40, marker="x")
            ax.add_collection3d(Poly3DCollection([_plane_patch(q, -o[i], 2.5)], alpha=0.35,
                                                 facecolor=color, edgecolor=color))
    pts = np.vstack([backbone_world_mm, p + far * o, p - far * o])
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))  # true proportions: millimetres are millimetres on every axis
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("robot and obstacle map (world frame)")

    # Top view in each ring's disk frame: the circumferential zones of paper Fig. 7(b).
    T_disk_world = np.linalg.inv(update.T_world_disk[0])
    p_d = p @ T_disk_world[:3, :3].T + T_disk_world[:3, 3]
    o_d = o @ T_disk_world[:3, :3].T
    z = config.zones
    for r_mm, style in ((radius, "-"), (radius + z.intrusion_mm, ":"), (radius + z.warning_mm, "--"),
                        (radius + far, "-.")):
        top.plot(r_mm * np.cos(circle), r_mm * np.sin(circle), style, color="0.5", lw=0.8)
    n0 = config.rings[0].n_units
    for i in range(n0):
        color = _rgb(update.zones[i])
        az = np.arctan2(o_d[i, 1], o_d[i, 0])
        sector = np.linspace(az - 0.35, az + 0.35, 20)
        reach = radius + (update.gap_mm[i] if np.isfinite(update.gap_mm[i]) else far)
        top.fill(np.r_[radius * np.cos(sector), reach * np.cos(sector[::-1])],
                 np.r_[radius * np.sin(sector), reach * np.sin(sector[::-1])], color=color, alpha=0.35)
        if np.isfinite(update.p_world_obstacle_mm[i, 0]):
            q = p_d[i] + update.gap_mm[i] * o_d[i]
            t = np.array([-o_d[i, 1], o_d[i, 0]])
            seg = np.stack([q[:2] - 2.5 * t, q[:2] + 2.5 * t])
            top.plot(seg[:, 0], seg[:, 1], color=color, lw=3)
        top.annotate(f"u{i}\n{Zone(int(update.zones[i])).name.lower()}\n"
                     + (f"{update.gap_mm[i]:.2f} mm" if np.isfinite(update.gap_mm[i]) else "—"),
                     (radius + far + 1.6) * o_d[i, :2], ha="center", va="center", fontsize=8)
    top.set_aspect("equal")
    lim = radius + far + 3.0
    top.set_xlim(-lim, lim)
    top.set_ylim(-lim, lim)
    top.set_xlabel("x_disk (mm)")
    top.set_ylabel("y_disk (mm)")
    top.set_title(f"{config.rings[0].name} seen down its disk axis:\nintrusion ≤ {z.intrusion_mm} mm (dotted), "
                  f"warning ≤ {z.warning_mm} mm (dashed)", fontsize=9)
    handles = [plt.Line2D([0], [0], color=_rgb(zz), lw=6) for zz in Zone]
    top.legend(handles, [zz.name.lower() for zz in Zone], loc="lower right", fontsize=8)
    fig.suptitle(title or f"circumsense map at t = {update.t_s:.2f} s")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_timeseries(path: str | Path, unit_names: Sequence[str], timeline: Sequence[TimelineRow],
                    *, intrusion_mm: float, warning_mm: float, max_distance_mm: float) -> Path:
    """Raw and filtered readings, estimated and true gaps, the gap interval and zones over time, one row
    per unit (``timeline``: :attr:`circumsense.apps.evaluation.Evaluator.timeline`)."""
    plt = _pyplot()
    t = np.array([row.t_s for row in timeline])
    raw = np.array([row.raw_counts for row in timeline])
    filt = np.array([row.filtered_counts for row in timeline])
    gap = np.array([row.gap_mm for row in timeline])
    top = max_distance_mm * 1.2
    # the interval, clipped to the plot: +inf (nothing bounds it from above) reaches the top
    lo = np.clip(np.array([row.gap_min_mm for row in timeline]), 0, top)
    hi = np.clip(np.array([row.gap_max_mm for row in timeline]), 0, top)
    true = np.array([row.true_gap_mm for row in timeline])
    zones = np.array([row.zones for row in timeline])
    n = len(unit_names)
    fig, axes = plt.subplots(n, 2, figsize=(13, 2.2 * n + 0.6), dpi=100, sharex=True, squeeze=False)
    for i, name in enumerate(unit_names):
        a, b = axes[i]
        a.plot(t, raw[:, i], color="0.65", lw=0.6, label="raw")
        a.plot(t, filt[:, i], color="C0", lw=1.0, label="filtered")
        a.set_ylabel(f"{name}\ncounts", fontsize=8)
        b.fill_between(t, lo[:, i], hi[:, i], where=np.isfinite(lo[:, i]), color="C0", alpha=0.18, lw=0,
                       label="gap interval ([tissue])")
        b.plot(t, np.clip(true[:, i], 0, top), color="k", lw=1.0, label="true gap")
        b.plot(t, gap[:, i], color="C3", lw=0.9, label="estimated gap")
        for zone in (Zone.WARNING, Zone.INTRUSION, Zone.UNKNOWN):
            mask = zones[:, i] == zone
            if mask.any():
                b.fill_between(t, 0, max_distance_mm * 1.2, where=mask, color=_rgb(zone), alpha=0.2, lw=0)
        b.axhline(intrusion_mm, color=_rgb(Zone.INTRUSION), ls=":", lw=0.8)
        b.axhline(warning_mm, color=_rgb(Zone.WARNING), ls=":", lw=0.8)
        b.set_ylim(0, max_distance_mm * 1.2)
        b.set_ylabel("gap (mm)", fontsize=8)
        if i == 0:
            a.legend(loc="upper right", fontsize=7)
            b.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)   (shading: detected warning / intrusion / unknown)")
    fig.suptitle("readings and gaps over time")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
