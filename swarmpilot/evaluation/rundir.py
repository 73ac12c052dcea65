"""A run directory: summary.json, trajectories.csv, slots.csv, events.json, plots (simulate, sim run)."""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from pathlib import Path

from swarmpilot.errors import InputError
from swarmpilot.evaluation.records import RunEvents
from swarmpilot.evaluation.summary import EvalScene, compute_summary, write_summary
from swarmpilot.evaluation.trajectories import Trajectories, read_trajectories_csv, write_trajectories_csv


def default_out_dir(mission_name: str, root: str | Path = "runs") -> Path:
    """runs/<mission>-<UTC timestamp>/ (DESIGN 8)."""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(root) / f"{mission_name}-{stamp}"


def prepare_out_dir(out: str | Path) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create ({exc.strerror})") from None
    return out


def write_run_dir(out: str | Path, scene: EvalScene, traj: Trajectories, slots: Trajectories | None,
                  events: RunEvents, *, hidden_ids: Sequence[str] = (), plots: bool = True,
                  extra: dict | None = None) -> dict:
    """Compute the summary from the tables and write every file of a run; returns the summary."""
    out = prepare_out_dir(out)
    summary = compute_summary(scene, traj, slots, events)
    if extra:
        summary.update(extra)
    write_trajectories_csv(out / "trajectories.csv", traj)
    if slots is not None:
        write_trajectories_csv(out / "slots.csv", slots)
    events.write(out / "events.json")
    write_summary(out / "summary.json", summary)
    if plots:
        from swarmpilot.evaluation.plots import plot_run

        plot_run(out, scene, traj, events, hidden_ids)
    return summary


def summarize_run_dir(out: str | Path, scene: EvalScene) -> dict:
    """Recompute the summary of a written run from its files (trajectories, slots, events)."""
    out = Path(out)
    traj = read_trajectories_csv(out / "trajectories.csv")
    slots = read_trajectories_csv(out / "slots.csv") if (out / "slots.csv").exists() else None
    events = RunEvents.read(out / "events.json") if (out / "events.json").exists() else RunEvents()
    return compute_summary(scene, traj, slots, events)
