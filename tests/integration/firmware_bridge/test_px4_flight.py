"""The bridge flies the simulated PX4: takeoff through offboard, tracking, denial in the air, the
in-process watchdog, and PX4's own failsafe when the bridge process is killed."""

from __future__ import annotations

import math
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
            assert _dist(est, target) < 0.2, (est, target, b.mode, b.stall_events, b.streamer.stats())
            # The truth also carries the flow estimate's drift (simulated, unseen by any autopilot).
            assert _dist(truth, target) < 0.6, (truth, target)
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
    assert _dist(final["pos_map_m"][:2], target[:2]) < 0.7  # landed under the target, plus estimate drift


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
            here, est_here = sitl.truth()["pos_map_m"], b.position_map_m()
            sitl.wait_sim_s(4.0)
            later, est_later = sitl.truth()["pos_map_m"], b.position_map_m()
        assert _dist(est_here, est_later) < 0.1, (est_here, est_later)  # holds its estimate
        assert _dist(here, later) < 0.4, (here, later)  # truth: plus the flow estimate's drift
        assert later[2] == pytest.approx(ALT_M, abs=0.2)
        assert b.armed
        b.land()
        b.wait_landed(timeout_s=90.0)


@pytest.mark.parametrize(("action", "expected_mode"), [("hold", "AUTO.LOITER"), ("land", "AUTO.LAND")])
def test_a_killed_bridge_process_leaves_px4_in_its_configured_offboard_loss_action(
    sitl_factory, tools, tmp_path: Path, action: str, expected_mode: str
) -> None:
    sitl = sitl_factory(13)
    r = tools.kill_flying_bridge(sitl, action, expected_mode, tmp_path)
    assert r["mode_before"] == "OFFBOARD"
    t_switch, t_kill, aloft, later = r["t_switch"], r["t_kill"], r["aloft"], r["later"]
    # PX4: COM_OF_LOSS_T = 1 s, then the action (reference: 1.13-1.19 s in CURRENT_MODE); our reading
    # adds up to ~0.5 s of polling on a busy machine.
    assert 0.9 < t_switch - t_kill < 2.5, t_switch - t_kill
    if action == "hold":
        assert later["armed"] and later["pos_map_m"][2] == pytest.approx(ALT_M, abs=0.25)
        assert _dist(r["est_later"], r["est_aloft"]) < 0.15  # holding, not PX4's default drifting descent
        assert _dist(later["pos_map_m"], aloft) < 0.8  # truth: plus the flow estimate's drift
    else:
        assert later["pos_map_m"][2] < aloft[2] - 0.5  # descending in place (0.7 m/s)
        assert _dist(later["pos_map_m"][:2], aloft[:2]) < 0.3
