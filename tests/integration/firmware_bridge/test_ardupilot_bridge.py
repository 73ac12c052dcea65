"""The bridge flies the simulated ArduCopter (sitl --autopilot ardupilot): GUIDED takeoff with
NAV_TAKEOFF, tracking, ArduPilot's refusals as typed errors, the watchdog's BRAKE, the GCS failsafe
when the bridge process dies, and the bring-up tool."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_bridge import Autopilot, CommandDenied, MapSetpoint

ALT_M = 1.5
REPO = Path(__file__).resolve().parents[3]


def test_bridge_detects_ardupilot_and_a_refused_arm_carries_failed_and_the_reason(
    sitl_factory, tools
) -> None:
    sitl = sitl_factory(16, "ardupilot", ["SIM_EKF_READY_S=1000"])  # the estimate never becomes ready
    with tools.connect(sitl) as b:
        assert b.autopilot is Autopilot.ARDUPILOT
        assert b.info.firmware_version == "4.7.0-dev"
        assert b.mode == "STABILIZE" and not b.armed
        assert b.rate_requests["RAW_IMU"] == "ok" and b.rate_requests["LOCAL_POSITION_NED"] == "ok"
        assert b.preflight() == {"MAV_GCS_SYSID": 17.0, "FS_GCS_ENABLE": 7.0}
        b.set_mode("GUIDED")  # accepted disarmed before the estimate, as ArduCopter does
        with pytest.raises(CommandDenied) as exc:
            b.arm()
        assert exc.value.command == 400 and exc.value.result == 4 and exc.value.result_name == "FAILED"
        assert "Need Position Estimate" in exc.value.text
        with pytest.raises(CommandDenied) as exc:
            b.set_mode("LOITER")
        assert exc.value.result == 4
        assert b.mode == "GUIDED" and not b.armed


@pytest.mark.slow
def test_ardupilot_guided_takeoff_tracks_within_0_2_m_brakes_on_a_stall_and_lands(
    sitl_factory, tools
) -> None:
    sitl = sitl_factory(17, "ardupilot")
    logs: list[str] = []
    from firmware_bridge import Bridge

    b = Bridge(tools.config(sitl), log=logs.append)
    with b.connect():
        b.preflight()
        b.takeoff(ALT_M)
        assert "NAV_TAKEOFF to 1.50 m" in logs and b.mode == "GUIDED" and b.armed
        x0, y0, _ = tools.SPAWN_MAP_M
        target = (x0 - 1.0, y0 + 1.5, ALT_M)
        with tools.ControlLoop(b, MapSetpoint(target, 0.0, vel_map_m_s=(0.0, 0.0, 0.0))) as loop:
            # The setpoint carries a velocity, so ArduPilot would zero it after GUID_TIMEOUT (3 s) without
            # fresh messages; the streamer resends at 30 Hz, so tracking holds well past that.
            sitl.wait_sim_s(8.0)
            est, truth = b.position_map_m(), sitl.truth()["pos_map_m"]
            assert math.dist(est, target) < 0.2, (est, target)
            # The truth also carries the flow estimate's drift (simulated, unseen by any autopilot).
            assert math.dist(truth, target) < 0.6, (truth, target)
            loop.running.clear()  # the control loop stalls
            assert b.telemetry.wait_for(lambda: b.mode == "BRAKE", 30.0), b.stall_events
            assert b.streamer.stalled
            here, est_here = sitl.truth()["pos_map_m"], b.position_map_m()
            sitl.wait_sim_s(4.0)
            # BRAKE holds the estimate; the truth wanders with the flow estimate's drift (~0.03 m/s).
            assert math.dist(b.position_map_m(), est_here) < 0.1
            assert math.dist(sitl.truth()["pos_map_m"], here) < 0.4
        b.land()
        b.wait_landed(timeout_s=120.0)
    final = sitl.truth()
    assert (
        not final["armed"] and not final["crashed"] and final["pos_map_m"][2] == pytest.approx(0.0, abs=0.05)
    )


@pytest.mark.slow
def test_a_killed_bridge_process_leaves_ardupilot_braking_on_its_gcs_failsafe(
    sitl_factory, tools, tmp_path
) -> None:
    sitl = sitl_factory(18, "ardupilot")
    r = tools.kill_flying_bridge(sitl, "hold", "BRAKE", tmp_path)
    assert r["mode_before"] == "GUIDED"
    # FS_GCS_TIMEOUT 5 s after the last HEARTBEAT of MAV_GCS_SYSID (our 1 Hz heartbeat: up to 1 s more).
    assert 4.5 < r["t_switch"] - r["t_kill"] < 7.5, r
    assert r["later"]["armed"] and r["later"]["pos_map_m"][2] == pytest.approx(ALT_M, abs=0.25)
    assert math.dist(r["est_later"], r["est_aloft"]) < 0.15  # braked and holding (the estimate)
    assert math.dist(r["later"]["pos_map_m"], r["aloft"]) < 0.8  # truth: plus the estimate's drift


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarmpilot.gcs.cli", "bridge", *args]


@pytest.mark.slow
def test_bridge_check_and_hop_against_ardupilot(sitl_factory) -> None:
    sitl = sitl_factory(19, "ardupilot")
    r = subprocess.run(
        _cli(
            "check",
            "--connect",
            sitl.url,
            "--timeout-s",
            "30",
            "--command-timeout-s",
            "10",
            "--require",
            "imu,attitude,flow,range,local_position",
        ),
        capture_output=True,
        text=True,
        timeout=180,
        cwd=REPO,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "autopilot: ardupilot" in r.stdout and "firmware: 4.7.0-dev" in r.stdout
    assert "imu" in r.stdout and "(RAW_IMU)" in r.stdout
    r = subprocess.run(
        _cli(
            "hop",
            "--connect",
            sitl.url,
            "--alt",
            "1.5",
            "--hold-s",
            "3",
            "--timeout-s",
            "30",
            "--command-timeout-s",
            "10",
        ),
        capture_output=True,
        text=True,
        timeout=400,
        cwd=REPO,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    for step in (
        "preflight: MAV_GCS_SYSID=20, FS_GCS_ENABLE=7",
        "mode GUIDED confirmed",
        "NAV_TAKEOFF to 1.50 m",
        "holding for 3 s in GUIDED",
        "landed and disarmed",
        "done",
    ):
        assert step in r.stdout, (step, r.stdout)
    truth = sitl.truth()
    assert not truth["armed"] and truth["pos_map_m"][2] == pytest.approx(0.0, abs=0.05)
