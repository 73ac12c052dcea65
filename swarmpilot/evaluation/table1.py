"""The paper's Table I study: seeded random scenarios x c1, resumable parallel runs, table, box plots."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.evaluation.scenarios import GeneratorParams, generate_scenario
from swarmpilot.evaluation.solve_memo import SolveMemo, memo_loop_factory

C1_VALUES = (0.0, 25.0, 50.0, 75.0, 150.0, 300.0, 1000.0)

# Saska et al., Table I (300 random scenarios per c1): solutions with 2 / 1 / 0 maneuvers,
# mean minimal obstacle distance (m), mean trajectory curvature (1/m).
PAPER_TABLE1 = {
    0.0: (299, 1, 0, 1.25, 2.56),
    25.0: (257, 38, 5, 1.24, 3.08),
    50.0: (194, 85, 21, 1.23, 3.47),
    75.0: (140, 129, 31, 1.22, 3.89),
    150.0: (109, 150, 41, 1.19, 4.17),
    300.0: (92, 151, 57, 1.16, 4.43),
    1000.0: (38, 175, 87, 1.09, 5.04),
}

RUNS_FILE = "runs.jsonl"
CONFIG_FILE = "table1-config.json"
SETTINGS_FILE = "table1-settings.json"
_KEEP = ("exit_status", "reached_target", "collided", "flight_time_s", "maneuvers", "min_obstacle_distance_m",
         "mean_curvature_1_m", "formation_error_m", "planner_solve_ms", "replans", "wall_time_s", "message",
         "first_collision", "min_inter_vehicle_distance_m", "cpu_time_s")


@dataclass(frozen=True)
class Task:
    scenario: int
    c1: float
    mission_path: str
    seed: int
    max_time_s: float | None
    planner_overrides: tuple[tuple[str, float], ...] = ()


def run_task(task: Task, memo: SolveMemo | None = None) -> dict:
    """One closed-loop simulation of one scenario at one c1 (runs in a worker process).

    memo: NLP solves shared with the scenario's other c1 runs (evaluation.solve_memo; exact)."""
    from swarmpilot.config import load_mission
    from swarmpilot.simulation.closed_loop import SimOptions, simulate_mission

    t0 = time.perf_counter()
    cpu0 = time.process_time()
    rec: dict = {"scenario": task.scenario, "c1": task.c1}
    try:
        mission = load_mission(task.mission_path)
        dist = float(np.linalg.norm(np.asarray(mission.target_pos_m) - np.asarray(mission.start_pos_m)))
        max_t = task.max_time_s if task.max_time_s is not None else 30.0 + 5.0 * dist
        solves0, hits0 = (memo.solves, memo.hits) if memo is not None else (0, 0)
        res = simulate_mission(mission, SimOptions(c1=task.c1, seed=task.seed + task.scenario,
                                                   max_time_s=max_t,
                                                   planner_overrides=dict(task.planner_overrides)),
                               loop_factory=memo_loop_factory(memo) if memo is not None else None)
        rec.update({k: res.summary.get(k) for k in _KEEP})
        if memo is not None:
            rec["nlp_solves"] = memo.solves - solves0
            rec["nlp_solves_reused"] = memo.hits - hits0
    except Exception as exc:  # a crash is a result too: recorded, counted, not retried forever
        rec.update({"exit_status": "error", "reached_target": False, "collided": False,
                    "message": f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"})
    rec["wall_s"] = round(time.perf_counter() - t0, 3)
    rec["cpu_s"] = round(time.process_time() - cpu0, 3)  # load-independent cost of the run
    return rec


def run_scenario(tasks: Sequence[Task]) -> list[dict]:
    """The c1 runs of one scenario in one process, one after another, sharing their NLP solves."""
    memo = SolveMemo()
    return [run_task(t, memo) for t in tasks]


def _worker_init() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def load_done(out: Path) -> dict[tuple[int, float], dict]:
    """Finished runs recorded in out/runs.jsonl (a torn last line from an interruption is ignored)."""
    done: dict[tuple[int, float], dict] = {}
    path = out / RUNS_FILE
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            done[(int(rec["scenario"]), float(rec["c1"]))] = rec
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue
    return done


def _progress_bar(done: int, total: int, t_start: float, n_new: int, stream=sys.stderr) -> None:
    frac = done / total if total else 1.0
    width = 30
    el = time.perf_counter() - t_start
    eta = (el / n_new) * (total - done) if n_new else float("nan")
    bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
    eta_s = f"{eta / 60:5.1f} min" if math.isfinite(eta) else "   ?"
    stream.write(f"\rtable1 [{bar}] {done}/{total} runs  elapsed {el / 60:5.1f} min  eta {eta_s} ")
    stream.flush()


def prepare_scenarios(out: Path, n: int, seed: int, formation_path: Path,
                      gp: GeneratorParams | None = None) -> list[Path]:
    """Generate (or reuse) scenarios 0..n-1 into out/scenarios; refuses a different seed on resume."""
    gp = gp or GeneratorParams()
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / CONFIG_FILE
    cfg = {"seed": int(seed), "generator": asdict(gp), "formation": formation_path.name}
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        if old.get("seed") != cfg["seed"] or old.get("generator") != json.loads(json.dumps(cfg["generator"])):
            raise InputError(f"{out}: holds a study with seed {old.get('seed')} (or other generator "
                             "settings); use another --out or the same --seed")
    else:
        cfg_path.write_text(json.dumps(cfg, indent=1))
    sdir = out / "scenarios"
    sdir.mkdir(parents=True, exist_ok=True)
    local_formation = sdir / "formation.yaml"
    if not local_formation.exists():
        shutil.copyfile(formation_path, local_formation)
    paths = []
    for i in range(n):
        p = sdir / f"s{i:03d}.yaml"
        if not p.exists() or not (sdir / f"s{i:03d}.world.yaml").exists():
            p = generate_scenario(sdir, seed, i, local_formation, gp).mission_path
        paths.append(p)
    return paths


def run_study(out: Path, n_scenarios: int, seed: int, *, jobs: int | None = None,
              c1_values: Sequence[float] = C1_VALUES, formation_path: Path | None = None,
              max_time_s: float | None = None, progress: bool = True,
              on_record: Callable[[dict], None] | None = None,
              planner_overrides: dict | None = None) -> list[dict]:
    """Run every missing (scenario, c1) pair, appending each result to out/runs.jsonl as it finishes."""
    import multiprocessing as mp

    if n_scenarios < 1:
        raise InputError(f"--scenarios must be >= 1, got {n_scenarios}")
    out.mkdir(parents=True, exist_ok=True)
    formation_path = formation_path or _default_formation()
    paths = prepare_scenarios(out, n_scenarios, seed, formation_path)
    # a resumed study must run with the settings its recorded runs had
    settings = {"max_time_s": max_time_s,
                "planner_overrides": dict(sorted((planner_overrides or {}).items()))}
    spath = out / SETTINGS_FILE
    if spath.exists():
        old = json.loads(spath.read_text())
        if old != json.loads(json.dumps(settings)):
            raise InputError(f"{out}: holds runs made with {json.dumps(old)}; resume with the same "
                             "--max-time / --replan-period or use another --out")
    else:
        spath.write_text(json.dumps(settings) + "\n")
    done = load_done(out)
    po = tuple(sorted((planner_overrides or {}).items()))
    tasks = [Task(i, float(c), str(paths[i]), int(seed), max_time_s, po)
             for i in range(n_scenarios) for c in c1_values if (i, float(c)) not in done]
    total = n_scenarios * len(c1_values)
    n_done = total - len(tasks)
    jobs = max(1, jobs or os.cpu_count() or 1)
    t_start = time.perf_counter()
    n_new = 0
    runs_path = out / RUNS_FILE
    if runs_path.exists() and runs_path.stat().st_size and not runs_path.read_bytes().endswith(b"\n"):
        with open(runs_path, "a") as f:  # end a line torn by an interruption
            f.write("\n")
    with open(runs_path, "a") as sink:
        def record(rec: dict) -> None:
            nonlocal n_done, n_new
            sink.write(json.dumps(rec) + "\n")
            sink.flush()
            done[(rec["scenario"], rec["c1"])] = rec
            n_done += 1
            n_new += 1
            if on_record:
                on_record(rec)
            if progress:
                _progress_bar(n_done, total, t_start, n_new)

        if progress:
            _progress_bar(n_done, total, t_start, 0)
        # a scenario's c1 runs go to one process (they share their NLP solves), scenarios in parallel
        groups: dict[int, list[Task]] = {}
        for t in tasks:
            groups.setdefault(t.scenario, []).append(t)
        if jobs == 1 or len(groups) <= 1:
            for g in groups.values():
                memo = SolveMemo()
                for t in g:
                    record(run_task(t, memo))
        elif groups:
            ctx = mp.get_context("fork")
            with ctx.Pool(jobs, initializer=_worker_init) as pool:
                for recs in pool.imap_unordered(run_scenario, list(groups.values()), chunksize=1):
                    for rec in recs:
                        record(rec)
    if progress:
        sys.stderr.write("\n")
    return [done[(i, float(c))] for i in range(n_scenarios) for c in c1_values if (i, float(c)) in done]


def _default_formation() -> Path:
    root = Path(__file__).resolve().parents[2]
    return root / "config" / "formations" / "paper-4.yaml"


def _mean(vals: list[float]) -> float | None:
    vals = [v for v in vals if v is not None and math.isfinite(v)]
    return round(float(np.mean(vals)), 4) if vals else None


def aggregate(records: Sequence[dict], c1_values: Sequence[float] = C1_VALUES) -> list[dict]:
    """One row per c1: maneuver counts (over runs that reached the target), means, success, collisions."""
    rows = []
    for c in c1_values:
        rs = [r for r in records if float(r["c1"]) == float(c)]
        ok = [r for r in rs if r.get("reached_target")]
        man = [int(r.get("maneuvers") or 0) for r in ok]
        rows.append({
            "c1": c, "runs": len(rs), "reached": len(ok),
            "maneuvers_2plus": sum(m >= 2 for m in man), "maneuvers_1": sum(m == 1 for m in man),
            "maneuvers_0": sum(m == 0 for m in man),
            "mean_min_obstacle_distance_m": _mean([r.get("min_obstacle_distance_m") for r in ok]),
            "mean_curvature_1_m": _mean([r.get("mean_curvature_1_m") for r in ok]),
            "success_rate": round(len(ok) / len(rs), 4) if rs else None,
            "collisions": sum(1 for r in rs if r.get("collided")),
            "mean_flight_time_s": _mean([r.get("flight_time_s") for r in ok]),
            "failures": {s: sum(1 for r in rs if r.get("exit_status") == s)
                         for s in sorted({r.get("exit_status") for r in rs} - {"reached_target"})},
            "mean_wall_s": _mean([r.get("wall_s") for r in rs]),
            "mean_cpu_s": _mean([r.get("cpu_s") for r in rs]),
        })
    return rows


def _fmt(v, nd=2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def table_markdown(rows: Sequence[dict], meta: dict) -> str:
    lines = [f"# Table I: influence of the turn penalty c1 ({meta['scenarios']} scenarios, "
             f"seed {meta['seed']})",
             "",
             "Ours (closed-loop `swarmpilot simulate` per run; maneuver counts, distances, curvature and "
             "flight time over the runs that reached the target):", "",
             "| c1 | 2+ maneuvers | 1 maneuver | 0 maneuvers | mean min. obst. dist. [m] | mean curvature "
             "[1/m] | success | collisions | mean flight time [s] |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['c1']:g} | {r['maneuvers_2plus']} | {r['maneuvers_1']} | "
                     f"{r['maneuvers_0']} | "
                     f"{_fmt(r['mean_min_obstacle_distance_m'])} | {_fmt(r['mean_curvature_1_m'])} | "
                     f"{r['reached']}/{r['runs']} | {r['collisions']} | "
                     f"{_fmt(r['mean_flight_time_s'], 1)} |")
    lines += ["", "The paper (Saska et al., Table I; 300 scenarios per c1, CFSQP):", "",
              "| c1 | 2 maneuvers | 1 maneuver | 0 maneuvers | min. obst. dist. [m] | "
              "traj. curvature [1/m] |",
              "|---:|---:|---:|---:|---:|---:|"]
    for c, (m2, m1, m0, d, k) in PAPER_TABLE1.items():
        lines.append(f"| {c:g} | {m2} | {m1} | {m0} | {d:.2f} | {k:.2f} |")
    lines += ["", "Side by side (ours / paper):", "",
              "| c1 | 2+ man. | 1 man. | 0 man. | min. obst. dist. [m] | curvature [1/m] |",
              "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        p = PAPER_TABLE1.get(float(r["c1"]))
        if p is None:
            continue
        lines.append(f"| {r['c1']:g} | {r['maneuvers_2plus']} / {p[0]} | {r['maneuvers_1']} / {p[1]} | "
                     f"{r['maneuvers_0']} / {p[2]} | "
                     f"{_fmt(r['mean_min_obstacle_distance_m'])} / {p[3]:.2f} | "
                     f"{_fmt(r['mean_curvature_1_m'])} / {p[4]:.2f} |")
    fails = {k: sum(r_["failures"].get(k, 0) for r_ in rows) for r in rows for k in r["failures"]}
    lines += ["", f"Runs not reaching the target, by exit status: {json.dumps(fails) if fails else 'none'}.",
              f"Wall time of the study: {meta.get('wall_time_min', '-')} min with {meta.get('jobs')} "
              f"worker process(es) (this invocation; CPU time of all recorded runs: "
              f"{meta.get('runs_cpu_min', '-')} min).", "",
              "Curvature: mean over followers of total turning / arc length of the moving parts of each "
              "path (a turn in place during a migration is a maneuver, not curvature); see "
              "swarmpilot/evaluation/summary.py.", "",
              f"Every scenario's mission carries planner: {json.dumps(meta.get('scenario_planner', {}))} "
              "(swarmpilot/evaluation/scenarios.py, TABLE1_PLANNER: the cost scale at which a turn's "
              "clearance is worth the paper's range of c1). A scenario's c1 runs reuse their "
              "bit-identical NLP solves (swarmpilot/evaluation/solve_memo.py), so the CPU time is "
              "that of the distinct solves.", ""]
    return "\n".join(lines)


def plot_boxes(path: Path, records: Sequence[dict], c1_values: Sequence[float] = C1_VALUES) -> None:
    """Fig. 11: box plots of the minimal obstacle distance and the curvature per c1 (whisker 1.5 IQR)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, key, label in ((axs[0], "min_obstacle_distance_m", "minimal distance to obstacles [m]"),
                           (axs[1], "mean_curvature_1_m", "mean curvature [1/m]")):
        data = [[r[key] for r in records if float(r["c1"]) == float(c) and r.get("reached_target")
                 and r.get(key) is not None] or [np.nan] for c in c1_values]
        ax.boxplot(data, whis=1.5, flierprops={"marker": "+", "markeredgecolor": "r"},
                   medianprops={"color": "r"}, boxprops={"color": "b"})
        ax.set_xticks(range(1, len(c1_values) + 1), [f"{c:g}" for c in c1_values])
        ax.set_xlabel("c1")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 11 (ours): reached runs per c1")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(out: Path, records: Sequence[dict], meta: dict,
                  c1_values: Sequence[float] = C1_VALUES) -> dict:
    rows = aggregate(records, c1_values)
    meta = {"scenario_planner": dict(GeneratorParams().planner), **meta}
    data = {"meta": meta, "rows": rows,
            "paper": [{"c1": c, "maneuvers_2": v[0], "maneuvers_1": v[1], "maneuvers_0": v[2],
                       "mean_min_obstacle_distance_m": v[3], "mean_curvature_1_m": v[4]}
                      for c, v in PAPER_TABLE1.items()]}
    (out / "table1.json").write_text(json.dumps(data, indent=1) + "\n")
    (out / "table1.md").write_text(table_markdown(rows, meta))
    plot_boxes(out / "fig11.png", records, c1_values)
    return data
