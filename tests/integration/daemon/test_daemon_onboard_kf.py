"""swarmpilotd with estimation.source onboard_kf + one simulated PX4 (sitl instance 24) on loopback:
takeoff, hover, follow a straight leg and a turn, land on SIGTERM. The filter's estimate (flight log
`kf`) is compared with the simulator's ground truth (side channel) and with the autopilot's own
estimate (flight log `ap`), both on the autopilot's time line. Real time, generous timeouts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from swarmpilot.comms.convert import shape_to_msg
from swarmpilot.comms.election import Candidate
from swarmpilot.comms.messages import LeaderTrajectory, Mission
from swarmpilot.comms.session import CommsConfig, SwarmSession
from swarmpilot.comms.zconfig import loopback_overrides
from swarmpilot.daemon.flightlog import read_flight_log
from swarmpilot.formation import FollowerSlot, FormationShape, LeaderSegment
from swarmpilot.formation import LeaderTrajectory as FTraj

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[3]
# per run: sitl instance, hub port, daemon port, the daemon's estimation section
RUNS = {"onboard_kf": (24, 17560, 17561, "{source: onboard_kf}"),
        "autopilot_with_kf_shadow": (25, 17562, 17563, "{source: autopilot, log_kf: true}")}
SHAPE = FormationShape("one", 0.15, (FollowerSlot(1, 0.5, 0.0, 0.0),))
LEADER0 = (2.0, 2.0, 1.0)
SLOT0 = (1.5, 2.0, 1.0)
SPEED = 0.3
SEGMENTS = (LeaderSegment(8.0, SPEED, 0.0, 0.0), LeaderSegment(8.0, SPEED, 0.0, 0.15))


def _config(tmp: Path, swarm: str, run: str) -> Path:
    instance, hub_port, daemon_port, estimation = RUNS[run]
    p = tmp / "vehicle1.yaml"
    p.write_text(f"""version: 1
id: 1
swarm: {swarm}
mavlink: {{url: "udpin:127.0.0.1:{15540 + instance}", autopilot: px4, link_lost_s: 15}}
frame: {{origin_map_m: [{SLOT0[0]}, {SLOT0[1]}, 0.0]}}
zenoh: {{listen: ["tcp/127.0.0.1:{daemon_port}"], connect: ["tcp/127.0.0.1:{hub_port}"], multicast: false,
        lease_ms: 1000}}
follower: {{rate_hz: 25, stale_after_s: 2.0, at_target: hold}}
estimation: {estimation}
log: {{dir: "{tmp / 'logs'}", level: info}}
""")
    return p


def _ground_truth(path: Path) -> np.ndarray:
    """(T, 5): sim time (= the autopilot's time since boot), x, y, z, armed of vehicle 0."""
    rows = []
    for line in path.read_text().splitlines():
        try:
            v = json.loads(line)["vehicles"][0]
        except (ValueError, KeyError, IndexError):
            continue
        rows.append([v["t_s"], *v["pos_map_m"], float(bool(v["armed"]))])
    return np.array(rows)


def _command(session: SwarmSession, kind: str, timeout_s: float = 30.0):
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        acks = session.send_command(kind, 1, timeout_s=2.0)
        if acks and acks[0].accepted:
            return acks[0]
        last = acks
        time.sleep(0.5)
    raise AssertionError(f"{kind} not accepted: {last}")


def _errors(t: np.ndarray, pos: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(N, 2): horizontal and vertical error of pos (stamped t on the autopilot's clock) to the truth."""
    truth = np.stack([np.interp(t, gt[:, 0], gt[:, k]) for k in (1, 2, 3)], axis=1)
    d = pos - truth
    return np.stack([np.hypot(d[:, 0], d[:, 1]), np.abs(d[:, 2])], axis=1)


@pytest.mark.parametrize("run", list(RUNS))
def test_the_onboard_kf_estimate_of_a_sitl_flight_is_compared_with_truth_and_the_autopilot(tmp_path, run, states):
    """onboard_kf: the filter flies the vehicle (setpoints corrected by its offset to the autopilot);
    autopilot_with_kf_shadow: the autopilot's estimate flies it and the filter only runs alongside."""
    instance, hub_port, _, _ = RUNS[run]
    swarm = "kf" + uuid.uuid4().hex[:6]
    cfg = _config(tmp_path, swarm, run)
    env = {**os.environ, "MAVLINK20": "1", "PYTHONUNBUFFERED": "1"}
    world = tmp_path / "empty.yaml"
    world.write_text("version: 1\nbounds: {min_m: [0, 0, 0], max_m: [12, 8, 3]}\nobstacles: []\n")
    gt_path = tmp_path / "ground_truth.jsonl"
    err = open(tmp_path / "daemon.err", "w")  # noqa: SIM115
    sim_err = open(tmp_path / "sitl.err", "w")  # noqa: SIM115
    sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "--world", str(world), "--vehicles", "1",
                             "--spawn", f"{SLOT0[0]},{SLOT0[1]}", "--first-instance", str(instance),
                             "--no-gcs-link", "--ground-truth", str(gt_path)],
                            cwd=ROOT, env=env, stderr=sim_err, stdout=sim_err)
    proc = None
    with SwarmSession(CommsConfig(swarm=swarm, zenoh_overrides=loopback_overrides(hub_port)), "gcs") as hub:
        hub.subscribe_states(states)
        mission = Mission(name="one", issuer="gcs", t_s=time.time(), start_pos_map_m=LEADER0,
                          start_yaw_rad=0.0, target_pos_map_m=(10.0, 6.0, 1.0), target_radius_m=0.4,
                          shape=shape_to_msg(SHAPE), world_ref="empty", bounds_min_m=(0.0, 0.0, 0.0),
                          bounds_max_m=(12.0, 8.0, 3.0))
        hub.serve_mission(lambda: mission)
        token = hub.declare_planner_alive(Candidate(1, "gcs"))  # noqa: F841 - the term's planner is alive
        proc = subprocess.Popen([sys.executable, "-m", "swarmpilot.daemon.main", "--config", str(cfg)],
                                cwd=ROOT, env=env, stderr=err, stdout=err)
        stop = threading.Event()
        try:
            states.wait(lambda s: s.lifecycle == "ready", 90.0, "ready")
            hub.publish_mission(mission)
            _command(hub, "takeoff")
            states.wait(lambda s: s.lifecycle == "formation", 90.0, "formation (takeoff done)")
            time.sleep(4.0)  # hover at the slot
            _command(hub, "start")
            t0 = time.time() + 1.0
            ft = FTraj(t0, LEADER0, 0.0, SEGMENTS)
            msg = LeaderTrajectory.from_formation(ft, SHAPE, epoch=1, seq=0, planner_id="gcs",
                                                  planner_priority=1, dt_s=0.1)

            def planner() -> None:
                seq = 0
                while not stop.wait(0.3):
                    seq += 1
                    hub.publish_trajectory(LeaderTrajectory(
                        **{**{f: getattr(msg, f) for f in msg.__struct_fields__}, "seq": seq}))

            threading.Thread(target=planner, daemon=True).start()
            time.sleep(max(0.0, t0 + sum(s.duration_s for s in SEGMENTS) + 2.0 - time.time()))
            proc.send_signal(signal.SIGTERM)
            code = proc.wait(timeout=120.0)
            assert code == 0
        finally:
            stop.set()
            for pr in (proc, sitl):
                if pr is not None and pr.poll() is None:
                    pr.send_signal(signal.SIGINT) if pr is sitl else pr.kill()
                    try:
                        pr.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        pr.kill()
                        pr.wait()
            err.close()
            sim_err.close()
    gt = _ground_truth(gt_path)
    recs = read_flight_log(tmp_path / "logs" / "flight-1.jsonl")
    ticks = [r for r in recs if r["type"] == "tick" and r.get("kf") and r.get("ap")
             and r["lifecycle"] in ("formation", "mission", "hold")]
    assert len(ticks) > 100, "too few airborne ticks with both estimates"
    used = "onboard_kf" if run == "onboard_kf" else "autopilot"
    assert all(r["est"]["source"] == used for r in ticks)
    kf_t = np.array([r["kf"]["t_boot_s"] for r in ticks])
    kf_p = np.array([r["kf"]["pos_map_m"] for r in ticks])
    ap_t = np.array([r["ap"]["autopilot_t_s"] for r in ticks])
    ap_p = np.array([r["ap"]["pos_map_m"] for r in ticks])
    sig = np.sqrt(np.array([[r["kf"]["pos_cov_m2"][k][k] for k in range(3)] for r in ticks]))
    e_kf, e_ap = _errors(kf_t, kf_p, gt), _errors(ap_t, ap_p, gt)
    moved = float(np.hypot(*(gt[:, 1:3].max(axis=0) - gt[:, 1:3].min(axis=0))))
    flight_s = float(kf_t[-1] - kf_t[0])
    counters = next(r["daemon"] for r in reversed(recs) if r["type"] == "counters")
    kf_counts = {k: v for k, v in counters.items() if k.startswith("kf_")}

    def row(name, e):
        return (f"{name}: horizontal RMS {np.sqrt(np.mean(e[:, 0] ** 2)):.3f} m, max {e[:, 0].max():.3f} m, "
                f"final {e[-1, 0]:.3f} m; vertical RMS {np.sqrt(np.mean(e[:, 1] ** 2)):.3f} m, "
                f"max {e[:, 1].max():.3f} m")

    print(f"\n[{run}] airborne {flight_s:.1f} s (autopilot clock), path extent {moved:.2f} m, "
          f"{len(ticks)} ticks")
    print(row("onboard KF vs truth", e_kf))
    print(row("autopilot vs truth ", e_ap))
    print(f"KF 1-sigma at the end: x {sig[-1, 0]:.3f} y {sig[-1, 1]:.3f} z {sig[-1, 2]:.3f} m; "
          f"horizontal error / sigma (median) {np.median(e_kf[:, 0] / np.hypot(sig[:, 0], sig[:, 1])):.2f}")
    print(f"KF counters: {kf_counts}")
    assert gt[:, 3].max() == pytest.approx(SLOT0[2], abs=0.25)
    assert moved > 3.0  # it flew the leg and the turn
    assert gt[-1, 3] == pytest.approx(0.0, abs=0.05) and gt[-1, 4] == 0.0  # landed, disarmed
    assert kf_counts.get("kf_accepted_flow", 0) > 10 * flight_s
    assert kf_counts.get("kf_accepted_range", 0) > 5 * flight_s
    assert kf_counts.get("kf_error", 0) == 0 and counters.get("tick_error", 0) == 0
    # flow + IMU + range only: the filter drifts like any flow-only estimator; over ~30 s of this
    # flight it must stay within 0.5 m horizontally and 0.1 m vertically (RMS) of the truth
    assert np.sqrt(np.mean(e_kf[:, 0] ** 2)) < 0.5 and np.sqrt(np.mean(e_kf[:, 1] ** 2)) < 0.1
