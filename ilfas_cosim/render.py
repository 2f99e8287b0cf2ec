"""Top-down pictures of the harbour, its ships, case plans and judged encounters
(matplotlib, off-screen)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .cases.model import CaseFile
    from .colreg import Judgement, Tracks
    from .cosim.world import Harbour
    from .envs.harbour import HarbourSim

COLOURS = {"land": "#c8b88a", "breakwater": "#777777", "quay": "#999999", "pier": "#999999",
           "buoy": "#dd2222", "channel_lane": "#cfe8ff", "anchorage": "#eeeeee",
           "recreation_zone": "#ffe0e0", "region": "none"}
CASE_COLOURS = ["#e66101", "#5e3c99", "#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e",
                "#a6761d"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_harbour(ax: Axes, harbour: Harbour, labels: bool = False) -> None:
    from matplotlib.patches import Polygon

    for a in harbour.areas:
        colour = COLOURS.get(a.kind, "#dddddd")
        if colour == "none":
            continue
        ax.add_patch(Polygon(a.vertices[:, ::-1], closed=True, color=colour, zorder=1))
        if labels and a.kind in ("channel_lane", "anchorage", "recreation_zone"):
            c = a.vertices.mean(0)
            ax.text(c[1], c[0], a.name.replace("_", " "), fontsize=6, ha="center",
                    va="center", color="#555555", zorder=2, rotation=90 if a.kind ==
                    "channel_lane" else 0)
    for name, (kind, p) in harbour.points.items():
        ax.plot(p[1], p[0], "s" if kind == "berth" else "^", color="#2a7a2a", ms=4, zorder=2)
        if labels:
            ax.text(p[1] + 30, p[0], name, fontsize=6, color="#2a7a2a", zorder=2)
    n0, n1, e0, e1 = harbour.bounds
    ax.set_xlim(e0, e1)
    ax.set_ylim(n0, n1)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")


def draw_ships(ax: Axes, sim: HarbourSim, scale: float = 3.0) -> None:
    """Hull outlines, enlarged ``scale`` times so they show on a harbour-wide picture."""
    from matplotlib.patches import Polygon

    from .cosim.geometry import hull_outlines

    st = sim.execution.states
    hulls = hull_outlines(st[:, 0], st[:, 1], st[:, 2], sim.length * scale, sim.beam * scale)
    for k in range(len(sim.ids)):
        ax.add_patch(Polygon(hulls[k, :, :2][:, ::-1], closed=True,
                             color="#1a5fb4" if k == 0 else "#333333", zorder=3))


def figure_rgb(fig: Figure) -> np.ndarray:
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    _pyplot().close(fig)
    return image


def sim_picture(sim: HarbourSim) -> np.ndarray:
    """The env's ``render()``: an RGB top-down picture of the present state."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6), dpi=80)
    draw_harbour(ax, sim.harbour)
    draw_ships(ax, sim)
    ax.plot(sim.goals[:, 1], sim.goals[:, 0], "x", color="#22aa22", zorder=2)
    ax.set_title(f"t = {sim.execution.time:.0f} s")
    return figure_rgb(fig)


def case_picture(case_file: CaseFile, path: str | Path) -> Path:
    """Draw a case file's ships, starts, waypoints (numbered by event) and goals to a PNG, on
    its own map."""
    from .cases.plan import OWN, realise

    plt = _pyplot()
    harbour = case_file.harbour
    scenario, plans = realise(case_file, np.random.default_rng(0))
    fig, ax = plt.subplots(figsize=(8, 9), dpi=100)
    draw_harbour(ax, harbour, labels=True)
    own = scenario.ships[0]
    ax.plot(own.start[1], own.start[0], "o", color="#1a5fb4", ms=7, zorder=4,
            label=f"{OWN} ({case_file.own.preset})")
    ax.annotate("", xy=(own.goal[1], own.goal[0]), xytext=(own.start[1], own.start[0]),
                arrowprops={"arrowstyle": "->", "color": "#1a5fb4", "ls": "--"}, zorder=4)
    for k, plan in enumerate(plans):
        colour = CASE_COLOURS[(plan.case.index - 1) % len(CASE_COLOURS)]
        spec = scenario.ships[1 + k]
        path_pts = [spec.start[:2]] + [leg.waypoint for leg in plan.legs]
        pts = np.array(path_pts)
        label = f"{plan.case.name} ({plan.case.vessel_name})" if plan.number == 0 else None
        ax.plot(pts[:, 1], pts[:, 0], "-", color=colour, lw=1.2, zorder=4, label=label)
        ax.plot(pts[0, 1], pts[0, 0], "o", color=colour, ms=5, zorder=5)
        if plan.number == 0:
            for leg in plan.legs:
                tag = str(leg.event.index) if leg.event else "G"
                if leg.scripts:
                    tag += " " + "+".join(type(s).__name__ for s in leg.scripts)
                ax.plot(leg.waypoint[1], leg.waypoint[0], "o", mfc="white", mec=colour,
                        ms=6, zorder=5)
                ax.text(leg.waypoint[1] + 25, leg.waypoint[0] + 25, tag, fontsize=7,
                        color=colour, zorder=6)
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title(f"{case_file.name}: {case_file.description}", fontsize=9)
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def encounter_picture(harbour: Harbour, tracks: Tracks, judgement: Judgement,
                      path: str | Path, title: str,
                      recorded: dict[str, np.ndarray] | None = None) -> Path:
    """One episode's tracks and how its encounters were judged, to a PNG: every ship's
    track (own blue), each encounter's closest approach joined by a dotted line and marked
    with its rule, complied or the reasons it failed. ``recorded``: ship id -> (P, 2)
    north, east of the track it was given to follow (an AIS case's), drawn dashed beneath."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 8), dpi=100)
    draw_harbour(ax, harbour)
    for k, pts in enumerate((recorded or {}).values()):
        ax.plot(pts[:, 1], pts[:, 0], "--", color="#999999", lw=1.0, zorder=3,
                label="recorded (AIS)" if k == 0 else None)
    sailing = tracks.active
    for k, ship in enumerate(tracks.ids):
        rows = sailing[:, k]
        p = tracks.pose[rows, k, :2]
        colour = "#1a5fb4" if k == 0 else CASE_COLOURS[(k - 1) % len(CASE_COLOURS)]
        ax.plot(p[:, 1], p[:, 0], "-", color=colour, lw=1.6 if k == 0 else 1.1, zorder=4,
                label=ship)
        ax.plot(p[0, 1], p[0, 0], "o", color=colour, ms=5, zorder=5)
        ax.plot(p[-1, 1], p[-1, 0], ">", color=colour, ms=5, zorder=5)
    lines = []
    for e in judgement.encounters:
        k = tracks.ids.index(e.ship)
        i = int(np.argmin(np.abs(tracks.time - e.time_of_closest)))
        own, other = tracks.pose[i, 0, :2], tracks.pose[i, k, :2]
        mark = "#1b9e77" if e.complied else "#d62728"
        ax.plot([own[1], other[1]], [own[0], other[0]], ":", color=mark, lw=1.4, zorder=6)
        ax.plot([own[1], other[1]], [own[0], other[0]], "x", color=mark, ms=7, zorder=6)
        ax.text(other[1], other[0], f" {e.closest_hull:.0f} m", fontsize=7, color=mark,
                zorder=7)
        verdict = "complied" if e.complied else "; ".join(e.failures)
        lines.append(f"{e.ship}, {e.kind}, rule {e.rule}: {verdict}")
    # the picture frames the ships, not the whole chart (open sea is 10 km across)
    p = tracks.pose[..., :2][sailing]
    if len(p):
        lo, hi = p.min(0), p.max(0)
        span = max(float((hi - lo).max()), 400.0) * 0.55 + 100.0
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid[1] - span, mid[1] + span)
        ax.set_ylim(mid[0] - span, mid[0] + span)
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(title, fontsize=9)
    ax.text(0.01, 0.01, "\n".join(lines) or "no encounter", transform=ax.transAxes,
            fontsize=7, va="bottom", zorder=8,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "#999999"})
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
