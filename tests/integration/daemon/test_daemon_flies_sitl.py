"""One swarmpilotd process + one simulated PX4 (sitl instance 20) + Zenoh on loopback: takeoff to the
slot, follow a published trajectory, publish a sensed obstacle, land on SIGTERM. Real time (generous
timeouts: the machine is shared)."""

from __future__ import annotations

import math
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
INSTANCE = 20  # DESIGN 8: i >= 10 sends to 15540+i, listens on 15580+i
HUB_PORT, DAEMON_PORT = 17500, 17501
SHAPE = FormationShape("one", 0.15, (FollowerSlot(1, 0.5, 0.0, 0.0),))
LEADER0 = (2.0, 2.0, 1.0)
SLOT0 = (1.5, 2.0, 1.0)
SPEED = 0.3


def _config(tmp: Path, swarm: str) -> Path:
    text = f"""version: 1
id: 1
swarm: {swarm}
mavlink: {{url: "udpin:127.0.0.1:{15540 + INSTANCE}", autopilot: px4, link_lost_s: 15}}
frame: {{origin_map_m: [{SLOT0[0]}, {SLOT0[1]}, 0.0]}}
zenoh: {{listen: ["tcp/127.0.0.1:{DAEMON_PORT}"], connect: ["tcp/127.0.0.1:{HUB_PORT}"], multicast: false,
        lease_ms: 1000}}
follower: {{rate_hz: 25, stale_after_s: 2.0, at_target: hold}}
perception: {{source: sitl_udp, port: {17540 + INSTANCE}}}
planner: {{candidate: true, priority: 100}}  # a lower-ranked candidate: it warms a solver, never leads here
log: {{dir: "{tmp / 'logs'}", level: info}}
"""
    p = tmp / "vehicle1.yaml"
    p.write_text(text)
    return p


def _mission(swarm_node: str, t_s: float) -> Mission:
    return Mission(name="one", issuer=swarm_node, t_s=t_s, start_pos_map_m=LEADER0, start_yaw_rad=0.0,
                   target_pos_map_m=(8.0, 2.0, 1.0), target_radius_m=0.4, shape=shape_to_msg(SHAPE),
                   world_ref="empty", bounds_min_m=(0.0, 0.0, 0.0), bounds_max_m=(12.0, 6.0, 3.0))


def _ground_truth(path: Path) -> np.ndarray:
    """(T, 5) rows t_s (sim), x, y, z, armed of vehicle 0 from the simulator's side channel (read after
    the simulator stopped: the file is buffered while it runs)."""
    import json

    rows = []
    for line in path.read_text().splitlines():
        try:
            v = json.loads(line)["vehicles"][0]
        except (ValueError, KeyError, IndexError):
            continue
        rows.append([v["t_s"], *v["pos_map_m"], float(v["armed"] or v["crashed"] * 10)])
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


def test_swarmpilotd_takes_off_to_its_slot_follows_a_trajectory_and_lands_on_sigterm(tmp_path, states):
    swarm = "dt" + uuid.uuid4().hex[:6]
    cfg = _config(tmp_path, swarm)
    err = open(tmp_path / "daemon.err", "w")  # noqa: SIM115
    env = {**os.environ, "MAVLINK20": "1", "PYTHONUNBUFFERED": "1"}
    world = tmp_path / "empty.yaml"
    # A hidden panel 0.8 m beside the path: the simulator reports it once the vehicle is within 2 m.
    world.write_text("version: 1\nbounds: {min_m: [0, 0, 0], max_m: [12, 6, 3]}\nobstacles:\n"
                     "  - {id: panel, box: {min_m: [3.5, 2.8, 0], max_m: [3.7, 3.0, 3]}, hidden: true}\n")
    gt_path = tmp_path / "ground_truth.jsonl"
    sim_err = open(tmp_path / "sitl.err", "w")  # noqa: SIM115
    # The simulator in its own process: the machine is shared, and a starved test process must not
    # slow the vehicle's physics (or the other way round).
    sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "--world", str(world), "--vehicles", "1",
                             "--spawn", f"{SLOT0[0]},{SLOT0[1]}", "--first-instance", str(INSTANCE),
                             "--no-gcs-link", "--ground-truth", str(gt_path)],
                            cwd=ROOT, env=env, stderr=sim_err, stdout=sim_err)
    with SwarmSession(CommsConfig(swarm=swarm, zenoh_overrides=loopback_overrides(HUB_PORT)), "gcs") as hub:
        hub.subscribe_states(states)
        from swarmpilot.comms.mapstore import MapStore

        shared_map = MapStore()
        hub.subscribe_map(shared_map.put, shared_map.remove)
        mission = _mission("gcs", time.time())
        hub.serve_mission(lambda: mission)
        token = hub.declare_planner_alive(Candidate(1, "gcs"))  # noqa: F841 - the term's planner is alive
        proc = subprocess.Popen([sys.executable, "-m", "swarmpilot.daemon.main", "--config", str(cfg)],
                                cwd=ROOT, env=env, stderr=err, stdout=err)
        try:
            states.wait(lambda s: s.lifecycle == "ready", 90.0, "ready")
            hub.publish_mission(mission)
            _command(hub, "takeoff")
            states.wait(lambda s: s.lifecycle == "formation", 90.0, "formation (takeoff done)")
            time.sleep(1.0)
            with states.lock:
                p = states.latest.pos_map_m  # the daemon's estimate (LOCAL_POSITION_NED in the map)
            assert p[2] == pytest.approx(SLOT0[2], abs=0.2)
            assert math.hypot(p[0] - SLOT0[0], p[1] - SLOT0[1]) < 0.25

            _command(hub, "start")
            t0 = time.time() + 1.0
            ft = FTraj(t0, LEADER0, 0.0, (LeaderSegment(10.0, SPEED, 0.0, 0.0),))
            msg = LeaderTrajectory.from_formation(ft, SHAPE, epoch=1, seq=0, planner_id="gcs",
                                                  planner_priority=1, dt_s=0.1)
            stop = threading.Event()

            published: dict[int, float] = {}

            def planner() -> None:  # a planner republishes the same plan with a newer seq
                seq = 0
                while not stop.wait(0.3):
                    seq += 1
                    published[seq] = time.time()
                    hub.publish_trajectory(LeaderTrajectory(
                        **{**{f: getattr(msg, f) for f in msg.__struct_fields__}, "seq": seq}))

            pub = threading.Thread(target=planner, daemon=True)
            pub.start()
            time.sleep(max(0.0, t0 + 8.0 - time.time()))
            with states.lock:
                assert states.latest.lifecycle == "mission", states.seen
                assert states.latest.leader_id == "gcs" and states.latest.leader_epoch == 1

            deadline = time.monotonic() + 20.0
            while shared_map.get("panel") is None and time.monotonic() < deadline:
                time.sleep(0.1)
            panel = shared_map.get("panel")
            assert panel is not None and panel.source == "sensed" and panel.origin == "1"
            assert np.min(np.array(panel.vertices_m), axis=0)[:2] == pytest.approx([3.5, 2.8], abs=1e-6)
            proc.send_signal(signal.SIGTERM)
            code = proc.wait(timeout=90.0)
            stop.set()
            assert code == 0
        finally:
            for pr in (proc, sitl):
                if pr.poll() is None:
                    pr.send_signal(signal.SIGINT) if pr is sitl else pr.kill()
                    try:
                        pr.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        pr.kill()
                        pr.wait()
            err.close()
            sim_err.close()
    gt = _ground_truth(gt_path)
    assert gt[:, 3].max() == pytest.approx(SLOT0[2], abs=0.2)  # climbed to the slot height, no higher
    assert gt[-1, 3] == pytest.approx(0.0, abs=0.05) and gt[-1, 4] == 0.0  # landed, disarmed, not crashed
    # flew +x along the leader; the lateral bound allows for the simulated flow estimate's drift from
    # the truth (the daemon flies its estimate, as on a real vehicle)
    assert gt[-1, 1] > SLOT0[0] + 1.0 and abs(gt[-1, 2] - SLOT0[1]) < 0.3
    recs = read_flight_log(tmp_path / "logs" / "flight-1.jsonl")
    trans = [r["to"] for r in recs if r["type"] == "transition"]
    assert trans[:4] == ["linking", "preflight", "ready", "takeoff"]
    assert "mission" in trans and trans[-2:] == ["landing", "landed"]
    ticks = [r for r in recs if r["type"] == "tick" and r["lifecycle"] == "mission" and r["cmd"]]
    moving = [r for r in ticks if r["hold"] is None and r["t_s"] < t0 + 8.0 and r["t_s"] > t0 + 0.5]
    assert moving, "no tick while following"
    for r in moving:  # the curvilinear slot of a straight leg: 0.5 m behind the leader, velocity fed forward
        lead_x = LEADER0[0] + SPEED * (r["t_s"] - t0)
        assert r["desired"]["pos_map_m"] == pytest.approx([lead_x - 0.5, SLOT0[1], SLOT0[2]], abs=0.02)
        assert r["cmd"]["vel_map_m_s"] == pytest.approx([SPEED, 0.0, 0.0], abs=1e-9)
    est = np.array([r["est"]["pos_map_m"] for r in moving])
    assert np.abs(est[:, 1] - SLOT0[1]).max() < 0.15 and np.abs(est[:, 2] - SLOT0[2]).max() < 0.15
    # Along-track lag grows when the shared machine starves the simulator: it then runs slower than
    # the wall clock that times the trajectory. Allow 0.25 m plus the distance the leader gains while
    # the simulator falls behind (its real-time factor over the follow phase, from the autopilot's
    # own time stamps of the estimates).
    t_ap = np.array([r["est"]["autopilot_t_s"] for r in moving])
    t_wall = np.array([r["t_s"] for r in moving])
    rtf = min(1.0, (t_ap[-1] - t_ap[0]) / (t_wall[-1] - t_wall[0]))
    err = np.array([r["formation_error_m"] for r in moving])
    bound = 0.25 + (1.0 - rtf) * SPEED * (t_wall[-1] - t0)
    print(f"simulator real-time factor {rtf:.2f}; formation error median {np.median(err):.3f} m, "
          f"max {err.max():.3f} m (bound {bound:.2f} m); loop ticks {recs[-2].get('daemon', {})}")
    assert np.median(err) < bound
    assert recs[-1]["type"] == "stop" and recs[-1]["exit_code"] == 0
    # publication -> adopted by the follower (the setpoint goes to the streamer in the same tick, and
    # the streamer sends on update): the daemon's share of the end-to-end latency
    lat = np.array([r["t_s"] - published[r["seq"]] for r in recs
                    if r["type"] == "trajectory" and r["seq"] in published]) * 1000.0
    print(f"trajectory publication -> follower: n={lat.size}, p50 {np.percentile(lat, 50):.1f} ms, "
          f"p99 {np.percentile(lat, 99):.1f} ms")
    assert lat.size >= 20 and np.percentile(lat, 50) < 200.0
