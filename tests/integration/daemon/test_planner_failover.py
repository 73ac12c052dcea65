"""Two planner-only swarmpilotd processes on loopback Zenoh fly the corridor mission's virtual leader for
four ideal followers simulated in the test; SIGKILL of the leader: the other takes over with a higher
epoch and resumes where the lost leader left the formation."""

from __future__ import annotations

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

from swarmpilot.comms.convert import mission_to_msg
from swarmpilot.comms.election_node import TrajectoryFollower
from swarmpilot.comms.messages import VehicleState
from swarmpilot.comms.session import CommsConfig, SwarmSession
from swarmpilot.comms.zconfig import loopback_overrides
from swarmpilot.config import load_mission
from swarmpilot.daemon.follower import FollowerCore

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[3]
HUB, PA, PB = 17510, 17511, 17512


def _planner_config(tmp: Path, swarm: str, node: str, prio: int, port: int, connect: list[int]) -> Path:
    p = tmp / f"{node}.yaml"
    eps = ", ".join(f'"tcp/127.0.0.1:{c}"' for c in connect)
    p.write_text(f"""version: 1
id: {node}
swarm: {swarm}
zenoh: {{listen: ["tcp/127.0.0.1:{port}"], connect: [{eps}], multicast: false, lease_ms: 1000}}
planner: {{candidate: true, priority: {prio}, replan_rate_hz: 10}}
log: {{dir: "{tmp / 'logs'}", level: info}}
""")
    return p


class IdealFollowers:
    """Vehicles 1..n that sit exactly on their commanded slots, publishing VehicleState at 10 Hz."""

    def __init__(self, session: SwarmSession, mission) -> None:
        self.s = session
        self.ids = [f.id for f in mission.formation.followers]
        self.slots = {i: p for i, p in zip(self.ids, mission.start_slots_map_m(), strict=True)}
        self.cores = {i: FollowerCore(i, stale_after_s=2.0, clock=time.time) for i in self.ids}
        self.lock = threading.Lock()
        self.received: list = []  # (wall time, LeaderTrajectory)
        self.holds_on_loss = 0
        self.stop = threading.Event()
        self.gate = TrajectoryFollower(session, self._on_traj).start()

    def _on_traj(self, traj) -> None:
        with self.lock:
            self.received.append((time.time(), traj))
            for c in self.cores.values():
                c.set_trajectory(traj)

    def run(self) -> None:
        while not self.stop.wait(0.1):
            lost = self.gate.leader_lost
            with self.lock:
                for i in self.ids:
                    out = self.cores[i].step(None, leader_lost=lost, hold_at=None)
                    if out.cmd is not None:
                        self.slots[i] = np.array(out.cmd.pos_map_m)
                    if lost and out.hold == "leader_lost":
                        self.holds_on_loss += 1
                states = [(i, tuple(float(v) for v in self.slots[i])) for i in self.ids]
            for i, p in states:
                self.s.publish_state(VehicleState(
                    id=i, t_s=time.time(), pos_map_m=p, vel_map_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0,
                    pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle="mission",
                    mode="OFFBOARD", armed=True, leader_id=self.gate.leader_id, leader_epoch=self.gate.epoch))

    def from_planner(self, pid: str) -> list:
        with self.lock:
            return [(t, m) for t, m in self.received if m.planner_id == pid]


def _wait(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_killing_the_leading_planner_hands_the_mission_to_the_next_candidate_which_resumes(tmp_path):
    swarm = "pf" + uuid.uuid4().hex[:6]
    mission = load_mission(ROOT / "config/missions/corridor.yaml")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = {}
    logs = []
    with SwarmSession(CommsConfig(swarm=swarm, zenoh_overrides=loopback_overrides(HUB)), "gcs") as hub:
        msg = mission_to_msg(mission, "gcs", time.time())
        hub.serve_mission(lambda: msg)
        fol = IdealFollowers(hub, mission)
        th = threading.Thread(target=fol.run, daemon=True)
        th.start()
        try:
            for node, prio, port, conn in (("pa", 1, PA, [HUB]), ("pb", 2, PB, [HUB, PA])):
                cfg = _planner_config(tmp_path, swarm, node, prio, port, conn)
                f = open(tmp_path / f"{node}.err", "w")  # noqa: SIM115
                logs.append(f)
                procs[node] = subprocess.Popen([sys.executable, "-m", "swarmpilot.daemon.main", "--config",
                                                str(cfg)], cwd=ROOT, env=env, stdout=f, stderr=f)
            hub.publish_mission(msg)
            # warm-up builds the solver in both processes (a minute or more on a loaded machine)
            _wait(lambda: len(fol.from_planner("pa")) >= 5, 400.0, "trajectories from pa")
            _wait(lambda: "solver for mission corridor ready" in (tmp_path / "pb.err").read_text(), 400.0,
                  "pb's warm-up")
            time.sleep(3.0)
            t_kill = time.time()
            procs["pa"].send_signal(signal.SIGKILL)
            procs["pa"].wait(10)
            last_pa = fol.from_planner("pa")[-1][1]
            _wait(lambda: fol.from_planner("pb"), 60.0, "trajectories from pb")
            t_b, first_b = fol.from_planner("pb")[0]
            failover_s = t_b - t_kill
            print(f"failover: first trajectory of the new leader {failover_s:.2f} s after SIGKILL")
            assert first_b.epoch > last_pa.epoch
            # (whether a follower tick fell into the gap and held depends on timing: with a 0.1-0.3 s
            # take-over it often does not; holding on leader loss is unit-tested in tests/unit/daemon)
            # resume: the new leader's virtual leader starts where the old one was when it vanished
            old = last_pa.to_formation().state_at(t_kill)
            new = first_b.to_formation().state_at(first_b.t0_s)
            assert np.linalg.norm(np.asarray(new.pos_map_m) - old.pos_map_m) < 0.5
            time.sleep(3.0)
            later = fol.from_planner("pb")[-1][1]
            assert later.to_formation().state_at(time.time()).pos_map_m[1] > new.pos_map_m[1] - 0.05
            assert failover_s < 10.0  # loaded shared machine; the closing note reports the number
        finally:
            fol.stop.set()
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
                    try:
                        p.wait(15)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
            for f in logs:
                f.close()
    assert procs["pb"].returncode == 0
