"""The bridge flies the simulated PX4: takeoff through offboard, tracking, denial in the air, the
in-process watchdog, and PX4's own failsafe when the bridge process is killed."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware_bridge import CommandDenied, MapSetpoint

pytestmark = pytest.mark.slow
ALT_M = 1.5


def _dist(a, b) -> float:
    return math.dist(a, b)


def test_px4_takeoff_enters_offboard_tracks_a_setpoint_within_0_2_m_refuses_disarm_aloft_and_lands(
    sitl_factory, tools
) -> None:
    sitl = sitl_factory(11)
    logs: list[str] = []
    from firmware_bridge import Bridge

    b = Bridge(tools.config(sitl), log=logs.append)
    with b.connect():
        b.preflight()
        b.takeoff(ALT_M)
        # Offboard entry: pre-stream, switch, confirmation from HEARTBEAT or CURRENT_MODE.
        assert any(s.startswith("mode OFFBOARD confirmed by") for s in logs), logs
        assert b.mode == "OFFBOARD" and b.armed
        assert sitl.truth()["pos_map_m"][2] == pytest.approx(ALT_M, abs=0.2)

        x0, y0, _ = tools.SPAWN_MAP_M
        target = (x0 + 1.5, y0 + 1.0, ALT_M)
        with tools.ControlLoop(b, MapSetpoint(target, 0.0)) as loop:
            sitl.wait_sim_s(8.0)
            est = b.position_map_m()
            truth = sitl.truth()["pos_map_m"]
            assert _dist(est, target) < 0.2, (est, target)
            assert _dist(truth, target) < 0.2, (truth, target)
            assert not b.streamer.stalled and not loop.errors
            # A command the autopilot refuses surfaces as a typed error with its MAV_RESULT.
            with pytest.raises(CommandDenied) as exc:
                b.disarm()
            assert exc.value.command == 400 and exc.value.result == 2  # DENIED
            assert "not landed" in exc.value.text
            assert b.armed
            b.land()
        b.wait_landed(timeout_s=90.0)
        assert not b.armed
    final = sitl.truth()
    assert not final["armed"] and not final["crashed"]
    assert final["pos_map_m"][2] == pytest.approx(0.0, abs=0.05)
    assert _dist(final["pos_map_m"][:2], target[:2]) < 0.3


def test_a_stalled_control_loop_makes_the_streamer_hold_and_request_px4_hold_mode(
    sitl_factory, tools
) -> None:
    sitl = sitl_factory(12)
    with tools.connect(sitl, watchdog_s=0.5) as b:
        b.preflight()
        b.takeoff(ALT_M)
        x0, y0, _ = tools.SPAWN_MAP_M
        target = (x0 + 1.0, y0, ALT_M)
        with tools.ControlLoop(b, MapSetpoint(target, 0.0)) as loop:
            sitl.wait_sim_s(6.0)
            assert b.mode == "OFFBOARD" and not b.streamer.stalled
            loop.running.clear()  # the control loop hangs; the process lives
            assert b.telemetry.wait_for(lambda: b.mode == "AUTO.LOITER", 30.0), b.stall_events
            assert b.streamer.stalled and b.streamer.stats().stalls == 1
            assert b.stall_events[0].startswith("stall: holding at NED")
            here = sitl.truth()["pos_map_m"]
            sitl.wait_sim_s(4.0)
            later = sitl.truth()["pos_map_m"]
        assert _dist(here, later) < 0.15, (here, later)  # holds, does not drift or descend
        assert later[2] == pytest.approx(ALT_M, abs=0.2)
        assert b.armed
        b.land()
        b.wait_landed(timeout_s=90.0)


CHILD = r"""
import sys, time
sys.path.insert(0, sys.argv[2])
from firmware_bridge import Bridge, BridgeConfig, MapLocalFrame, MapSetpoint
cfg = BridgeConfig(url=sys.argv[1], heartbeat_timeout_s=30.0, command_timeout_s=10.0,
                   command_retry_s=1.0, mode_timeout_s=10.0, frame=MapLocalFrame((3.0, 3.0, 0.0)),
                   offboard_loss_action=sys.argv[3])
b = Bridge(cfg).connect()
b.preflight()
b.takeoff(1.5)
print("READY", flush=True)
while True:
    b.set_setpoint(MapSetpoint((3.0, 3.0, 1.5), 0.0))
    time.sleep(0.05)
"""


@pytest.mark.parametrize(("action", "expected_mode"), [("hold", "AUTO.LOITER"), ("land", "AUTO.LAND")])
def test_a_killed_bridge_process_leaves_px4_in_its_configured_offboard_loss_action(
    sitl_factory, tools, tmp_path: Path, action: str, expected_mode: str
) -> None:
    sitl = sitl_factory(13)
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    repo = str(Path(__file__).resolve().parents[3])
    child = subprocess.Popen(
        [sys.executable, str(script), sitl.url, repo, action],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 240
        line = ""
        while "READY" not in line:
            line = child.stdout.readline()
            assert line or child.poll() is None, "bridge child exited"
            assert time.monotonic() < deadline, "bridge child never took off"
        # A watcher (another system id, sending to the vehicle's port, so the simulator copies its
        # traffic to it) is connected before the kill to time the switch.
        watch_url = f"udpout:127.0.0.1:{15580 + sitl.instance}"
        with tools.connect(sitl, url=watch_url, source_system=200) as watcher:
            assert watcher.mode == "OFFBOARD"
            sitl.wait_sim_s(2.0)
            child.send_signal(signal.SIGKILL)
            child.wait(10)
            t_kill = sitl.truth()["t_s"]
            aloft = sitl.truth()["pos_map_m"]
            assert watcher.telemetry.wait_for(lambda: watcher.mode == expected_mode, 60.0), watcher.mode
            t_switch = sitl.truth()["t_s"]
            sitl.wait_sim_s(5.0)
            later = sitl.truth()
        # PX4: COM_OF_LOSS_T = 1 s, then the action (reference: 1.13-1.19 s in CURRENT_MODE); our reading
        # adds up to ~0.5 s of polling on a busy machine.
        assert 0.9 < t_switch - t_kill < 2.5, t_switch - t_kill
        if action == "hold":
            assert later["armed"] and later["pos_map_m"][2] == pytest.approx(ALT_M, abs=0.25)
            assert _dist(later["pos_map_m"], aloft) < 0.3  # holding, not PX4's default drifting descent
        else:
            assert later["pos_map_m"][2] < aloft[2] - 0.5  # descending in place (0.7 m/s)
            assert _dist(later["pos_map_m"][:2], aloft[:2]) < 0.3
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
            child.wait(10)
