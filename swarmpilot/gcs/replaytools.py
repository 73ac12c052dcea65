"""Summaries and plots of flight logs for `swarmpilot replay` (read-only; matplotlib on demand)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.gcs.flightlog import FlightLog, tick_series


def _num(x: float | None, nd: int = 3) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def summarize_log(log: FlightLog) -> dict[str, Any]:
    t = [float(r["t_s"]) for r in log.records]
    states: list[str] = []
    for r in log.of_type("transition"):
        if not states:
            states.append(str(r.get("from")))
        states.append(str(r.get("to")))
    ts = tick_series(log)
    fe = ts.formation_error_m[np.isfinite(ts.formation_error_m)] if ts.t_s.size else np.zeros(0)
    holds = 0
    prev = None
    for h in ts.hold:
        if h is not None and prev is None:
            holds += 1
        prev = h
    return {
        "node_id": log.node_id,
        "vehicle_id": log.vehicle_id,
        "file": str(log.path),
        "records": len(log.records),
        "bad_lines": log.bad_lines,
        "other_versions": log.newer,
        "duration_s": _num(max(t) - min(t), 2) if t else 0.0,
        "states": states,
        "ticks": int(ts.t_s.size),
        "holds": holds,
        "formation_error_m": {
            "mean": _num(float(fe.mean())) if fe.size else None,
            "max": _num(float(fe.max())) if fe.size else None,
        },
        "commands": len(log.of_type("command")),
        "trajectories": len(log.of_type("trajectory")),
        "plan_steps": len(log.of_type("plan")),
        "obstacles_sensed": len(log.of_type("obstacle")),
    }


def summarize_logs(logs: Sequence[FlightLog]) -> dict[str, Any]:
    return {"nodes": [summarize_log(lg) for lg in logs]}


def plot_replay(logs: Sequence[FlightLog], out: Path) -> None:
    """Top view (estimate solid, commanded slot dashed, leader dotted) and formation error over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vehicles = [(lg, tick_series(lg)) for lg in logs if lg.vehicle_id is not None]
    vehicles = [(lg, ts) for lg, ts in vehicles if ts.t_s.size]
    plans = [r for lg in logs for r in lg.of_type("plan")]
    if not vehicles and not plans:
        raise InputError("replay: no tick or plan records to plot")
    t_ref = min([float(ts.t_s[0]) for _, ts in vehicles] + [float(r["t_s"]) for r in plans])
    fig, (ax_top, ax_err) = plt.subplots(1, 2, figsize=(13, 5.5))
    for k, (lg, ts) in enumerate(vehicles):
        color = f"C{k % 10}"
        est, des = ts.est_pos_map_m, ts.desired_pos_map_m
        ax_top.plot(est[:, 0], est[:, 1], "-", color=color, lw=1.2, label=f"vehicle {lg.vehicle_id} estimate")
        ax_top.plot(des[:, 0], des[:, 1], "--", color=color, lw=0.8, alpha=0.8)
        ax_err.plot(
            ts.t_s - t_ref, ts.formation_error_m, color=color, lw=1.0, label=f"vehicle {lg.vehicle_id}"
        )
        held = np.array([h is not None for h in ts.hold])
        if held.any():
            ax_err.fill_between(
                ts.t_s - t_ref,
                0,
                1,
                where=held,
                color=color,
                alpha=0.08,
                transform=ax_err.get_xaxis_transform(),
                step="mid",
            )
    lead = None
    for _, ts in vehicles:
        if np.isfinite(ts.leader_pos_map_m).any():
            lead = ts.leader_pos_map_m
            break
    if lead is None and plans:
        pts = [r.get("leader_pos_map_m") for r in plans]
        pts = [p for p in pts if isinstance(p, list) and len(p) == 3]
        lead = np.array(pts, float) if pts else None
    if lead is not None:
        ax_top.plot(lead[:, 0], lead[:, 1], ":", color="k", lw=1.2, label="virtual leader")
    for lg in logs:
        for r in lg.of_type("obstacle"):
            v = r.get("vertices_m")
            if isinstance(v, list) and v:
                a = np.array(v, float)
                ax_top.fill(a[:, 0], a[:, 1], color="tab:red", alpha=0.25)
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.set_xlabel("x (m)")
    ax_top.set_ylabel("y (m)")
    ax_top.set_title("top view: estimate (solid), commanded slot (dashed)")
    ax_top.legend(fontsize=7, loc="best")
    ax_err.set_xlabel("t (s)")
    ax_err.set_ylabel("formation error (m)")
    ax_err.set_title("formation error (shaded: holding)")
    if vehicles:
        ax_err.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
