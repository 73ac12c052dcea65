"""Plots of a run (paper Fig. 5-9): top and side views, leader velocity/yaw, cost per replan."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from swarmpilot.evaluation.records import RunEvents
from swarmpilot.evaluation.summary import EvalScene
from swarmpilot.evaluation.trajectories import LEADER_ID, Trajectories


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def polytope_vertices_m(poly) -> np.ndarray:
    """(n, 3) vertices of a geometry ConvexPolytope."""
    for name in ("vertices_m", "vertices"):
        v = getattr(poly, name, None)
        if v is not None:
            return np.asarray(v, dtype=float).reshape(-1, 3)
    raise TypeError(f"{type(poly).__name__} exposes no vertices")


def _hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull (monotone chain) of 2-D points, counter-clockwise."""
    pts = sorted(set(map(tuple, np.round(points, 9))))
    if len(pts) <= 2:
        return np.asarray(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.asarray(lower[:-1] + upper[:-1])


def _draw_obstacles(ax, scene: EvalScene, axes: tuple[int, int], hidden_ids: Sequence[str]) -> None:
    from matplotlib.patches import Polygon

    for ob in scene.obstacles:
        hull = _hull_2d(polytope_vertices_m(ob.polytope)[:, list(axes)])
        hidden = ob.id in hidden_ids
        ax.add_patch(Polygon(hull, closed=True, facecolor="none" if hidden else "tab:red",
                             edgecolor="tab:red", alpha=0.8 if hidden else 0.35,
                             hatch="//" if hidden else None, lw=1.0))


def plot_paths(path: str | Path, scene: EvalScene, traj: Trajectories, events: RunEvents,
               hidden_ids: Sequence[str] = ()) -> None:
    """Top (x-y) and side (x-z) views of leader and follower paths, obstacles, migrations."""
    plt = _pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.3, 1]})
    bmin, bmax = scene.bounds_min_m, scene.bounds_max_m
    for ax, axes, title in ((axs[0], (0, 1), "top view"), (axs[1], (0, 2), "side view")):
        _draw_obstacles(ax, scene, axes, hidden_ids)
        for j, vid in enumerate(traj.vehicle_ids):
            p = traj.pos_map_m[:, j]
            if vid == LEADER_ID:
                ax.plot(p[:, axes[0]], p[:, axes[1]], "b.", ms=1.5, label="virtual leader")
            else:
                ax.plot(p[:, axes[0]], p[:, axes[1]], "-", lw=1.0, label=f"MAV {vid}")
                ax.plot(p[0, axes[0]], p[0, axes[1]], "ko", ms=3)
                ax.plot(p[-1, axes[0]], p[-1, axes[1]], "ks", ms=3)
        for m in events.migrations:
            a, b = np.asarray(m.leader_before_map_m), np.asarray(m.leader_after_map_m)
            ax.plot([a[axes[0]], b[axes[0]]], [a[axes[1]], b[axes[1]]], "m--", lw=1.0)
            ax.plot(b[axes[0]], b[axes[1]], "m*", ms=9)
        tgt = scene.target_pos_m
        ax.add_patch(plt.Circle((tgt[axes[0]], tgt[axes[1]]), scene.target_radius_m, color="g",
                                fill=False, lw=1.5))
        ax.set_xlim(bmin[axes[0]], bmax[axes[0]])
        ax.set_ylim(bmin[axes[1]], bmax[axes[1]])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if axes[1] == 1 else "z [m]")
        ax.set_title(f"{scene.mission}: {title} (* = migration)")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def leader_profiles(traj: Trajectories, events: RunEvents | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, horizontal speed, vertical speed, unwrapped yaw) of the virtual leader as executed.

    Migration jumps of the leader are not motion: the speed across them is set to zero.
    """
    t = traj.t_s
    p = traj.positions(LEADER_ID)
    yaw = np.unwrap(traj.yaw_rad[:, traj.index_of(LEADER_ID)])
    if len(t) < 2:
        return t, np.zeros_like(t), np.zeros_like(t), yaw
    dt = np.diff(t)
    vh = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) / dt
    vv = np.diff(p[:, 2]) / dt
    jump = np.zeros(len(dt), dtype=bool)
    for m in (events.migrations if events is not None else ()):
        jump |= (t[:-1] < m.t_s + 1e-9) & (t[1:] >= m.t_s - 1e-9)
    vh[jump] = 0.0
    return t[1:], vh, vv, yaw[1:]


def plot_profiles(path: str | Path, traj: Trajectories, events: RunEvents) -> None:
    """Velocity and yaw of the virtual leader over time (paper Fig. 7)."""
    plt = _pyplot()
    t, vh, vv, yaw = leader_profiles(traj, events)
    fig, axs = plt.subplots(1, 2, figsize=(12, 4))
    axs[0].plot(t, vh, label="v_h")
    axs[0].plot(t, vv, label="v_v")
    axs[0].set_xlabel("t [s]")
    axs[0].set_ylabel("velocity [m/s]")
    axs[0].legend()
    axs[1].plot(t, np.degrees(yaw))
    axs[1].set_xlabel("t [s]")
    axs[1].set_ylabel("yaw [deg]")
    for ax in axs:
        for m in events.migrations:
            ax.axvline(m.t_s, color="m", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    axs[0].set_title("virtual leader velocity")
    axs[1].set_title("virtual leader yaw (dashed: migrations)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_costs(path: str | Path, events: RunEvents) -> None:
    """Cost of the plan found at each replan, and solve times (paper Fig. 9)."""
    plt = _pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(12, 4))
    rp = [r for r in events.replans if r.cost is not None and math.isfinite(r.cost)]
    axs[0].plot([r.t_s for r in rp], [r.cost for r in rp], ".-")
    axs[0].set_xlabel("t [s]")
    axs[0].set_ylabel("cost CF(X*)")
    axs[0].set_title("cost per replan")
    axs[1].plot([r.t_s for r in events.replans], [r.solve_ms for r in events.replans], ".")
    axs[1].set_xlabel("t [s]")
    axs[1].set_ylabel("solve time [ms]")
    if any(r.solve_ms > 0 for r in events.replans):
        axs[1].set_yscale("log")  # the cold first solve is orders of magnitude above the warm ones
    axs[1].set_title("planner solve time (log)")
    for ax in axs:
        for m in events.migrations:
            ax.axvline(m.t_s, color="m", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_run(out_dir: str | Path, scene: EvalScene, traj: Trajectories, events: RunEvents,
             hidden_ids: Sequence[str] = ()) -> list[Path]:
    """All plots of one run into out_dir; returns the files written."""
    out = Path(out_dir)
    files = [out / "paths.png", out / "profiles.png", out / "costs.png"]
    plot_paths(files[0], scene, traj, events, hidden_ids)
    plot_profiles(files[1], traj, events)
    plot_costs(files[2], events)
    return files
