"""Failover with the real planner service: two planner-only swarmpilotd candidates, stand-in vehicles that
follow the lifecycle (no autopilot). The elected planner is SIGKILLed while the vehicles fly the mission;
the other candidate must take over with a higher epoch, resume from the last trajectory, and publish."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import yaml

from swarmpilot.config import load_mission
from swarmpilot.gcs.board import StatusBoard
from swarmpilot.gcs.missionctl import MissionStarter, StartTimeouts

pytestmark = pytest.mark.slow  # two CasADi planners are built: about a minute on a shared machine


def _planner(tmp_path, bus, name: str, priority: int, port: int) -> subprocess.Popen:
    cfg = {
        "version": 1,
        "id": name,
        "swarm": bus.name,
        "zenoh": {
            "listen": [f"tcp/127.0.0.1:{port}"],
            "connect": [f"tcp/127.0.0.1:{bus.ports[0]}"],
            "multicast": False,
            "lease_ms": 1000,
        },
        "planner": {"candidate": True, "priority": priority},
        "log": {"dir": str(tmp_path / "flight")},
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    log = (tmp_path / f"{name}.log").open("w")
    return subprocess.Popen(
        [sys.executable, "-m", "swarmpilot.daemon.main", "--config", str(path)],
        stdout=log,
        stderr=subprocess.STDOUT,
    )


def test_killing_the_elected_planner_hands_over_to_the_next_candidate_which_resumes(
    bus, tmp_path, record_property
):
    got = []
    board = StatusBoard().attach(bus.hub)
    board.listen(lambda kind, m: got.append((time.time(), m)) if kind == "trajectory" else None)
    first = _planner(tmp_path, bus, "gcs", 0, bus.ports[-1])
    second = _planner(tmp_path, bus, "gcs2", 10, bus.ports[-2])
    try:
        for v in (1, 2, 3, 4):
            bus.swarm.start("daemon_stub", str(v), preflight_s=0.0)
        mission = load_mission("config/missions/corridor.yaml")
        MissionStarter(bus.hub, board, mission, StartTimeouts(60, 60, 60, 60, 30), say=lambda m: None).run()
        deadline = time.time() + 120
        while time.time() < deadline and len([g for g in got if g[1].planner_id == "gcs"]) < 5:
            time.sleep(0.1)
        from_first = [m for _, m in got if m.planner_id == "gcs"]
        assert len(from_first) >= 5, (tmp_path / "gcs.log").read_text()[-2000:]
        t_kill = time.time()
        first.send_signal(signal.SIGKILL)
        while time.time() < t_kill + 120 and not any(m.planner_id == "gcs2" for _, m in got):
            time.sleep(0.05)
        took = [(t, m) for t, m in got if m.planner_id == "gcs2"]
        assert took, (tmp_path / "gcs2.log").read_text()[-2000:]
        t_new, msg = took[0]
        failover_s = t_new - t_kill
        record_property("planner_failover_s", failover_s)
        print(
            f"planner failover (real planner service, SIGKILL): {failover_s:.2f} s, "
            f"epoch {from_first[-1].epoch} -> {msg.epoch}"
        )
        assert msg.epoch > from_first[-1].epoch
        # It resumes where the killed plan had the leader, not from the mission's start.
        last = from_first[-1].to_formation().state_at(t_kill).pos_map_m
        here = msg.to_formation().state_at(msg.t0_s).pos_map_m
        assert float(((last - here) ** 2).sum() ** 0.5) < 0.3
    finally:
        for p in (first, second):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
