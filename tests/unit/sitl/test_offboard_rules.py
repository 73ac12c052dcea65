"""PX4 v1.16 offboard rules and command replies, as shared/reference/px4-sitl-behaviour.md records them."""

from __future__ import annotations

import numpy as np
import pytest

from sitl import Simulator
from sitl.link import mavlink as M
from sitl.params import PARAM_INT32, PARAM_REAL32, int_to_bytewise_float
from sitl.px4 import HOLD, LAND, MAIN_AUTO, MAIN_OFFBOARD, MAIN_POSCTL, OFFBOARD, SUB_LOITER
from sitl.testing import LoopbackPilot

ACC, TMP, FAIL = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_FAILED
ARM, MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE
POS = 2552  # position + yaw


def _pilot(**kw) -> LoopbackPilot:
    return LoopbackPilot(Simulator(vehicles=[(0.0, 0.0, 0.0)], transport="loopback", gcs_link=False, **kw))


def _airborne_offboard(p: LoopbackPilot, alt: float = 2.0) -> None:
    p.wait_ready()
    p.stream(POS, pos=(0.0, 0.0, -alt))
    p.run(1.0)
    p.cmd(MODE, 1, 6)
    p.cmd(ARM, 1)
    p.run(6.0)
    assert p.sim.stacks[0].mode == OFFBOARD and p.sim.stacks[0].armed


def test_arm_before_ready_is_temporarily_rejected_with_statustext_then_accepted_when_ready() -> None:
    p = _pilot()
    p.run(0.5)
    p.cmd(ARM, 1)
    p.run(0.1)
    assert p.acks(ARM) == [TMP]
    assert "Arming denied: Resolve system health failures first" in p.texts()
    p.wait_ready()
    t = p.sim.t
    p.cmd(ARM, 1)
    p.run(0.1)
    assert p.acks(ARM, since=t) == [ACC]


def test_do_set_mode_is_acknowledged_twice_and_offboard_while_armed_without_setpoints_is_refused() -> None:
    p = _pilot()
    p.wait_ready()
    p.cmd(ARM, 1)
    p.run(0.2)
    t = p.sim.t
    p.cmd(MODE, 1 | 128, 6)  # what MAVSDK sends when armed
    p.run(0.1)
    assert p.acks(MODE, since=t) == [ACC, TMP]
    assert p.sim.stacks[0].mode == HOLD
    hb = p.last("HEARTBEAT")
    p.run(1.1)
    hb = p.last("HEARTBEAT")
    assert (hb.custom_mode >> 16) & 0xFF == MAIN_AUTO and (hb.custom_mode >> 24) == SUB_LOITER


def test_offboard_while_disarmed_is_accepted_but_arming_waits_for_setpoints() -> None:
    p = _pilot()
    p.wait_ready()
    t = p.sim.t
    p.cmd(MODE, 1, 6)
    p.run(1.2)
    assert p.acks(MODE, since=t) == [ACC, ACC]
    hb = p.last("HEARTBEAT")
    assert (hb.custom_mode >> 16) & 0xFF == MAIN_OFFBOARD
    p.cmd(ARM, 1)
    p.run(0.1)
    assert p.acks(ARM) == [TMP]
    assert not p.sim.stacks[0].armed
    p.stream(POS, pos=(0.0, 0.0, -1.0))
    p.run(1.0)
    t = p.sim.t
    p.cmd(ARM, 1)
    p.run(0.1)
    assert p.acks(ARM, since=t) == [ACC]


def test_offboard_with_prestream_is_visible_in_current_mode_within_50_ms() -> None:
    p = _pilot()
    p.wait_ready()
    p.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_CURRENT_MODE, 50_000)
    p.stream(POS, pos=(0.0, 0.0, -1.0))
    p.cmd(ARM, 1)
    p.run(1.0)
    t = p.sim.t
    p.cmd(MODE, 1 | 128, 6)
    p.run(0.5)
    assert p.acks(MODE, since=t) == [ACC, ACC]
    first = [tt for tt, m in p.of_type("CURRENT_MODE", since=t) if (m.custom_mode >> 16) & 0xFF == MAIN_OFFBOARD]
    assert first and first[0] - t < 0.05
    # CURRENT_MODE is capped at 2 Hz even when 20 Hz is requested.
    n = len(p.of_type("CURRENT_MODE", since=t + 0.1))
    p.run(2.0)
    assert 3 <= len(p.of_type("CURRENT_MODE", since=t + 0.1)) - n <= 5


def _loss_mode_times(p: LoopbackPilot, seconds: float) -> tuple[float, list[tuple[float, tuple[int, int]]]]:
    p.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_CURRENT_MODE, 50_000)
    p.run(0.3)
    t_stop = p.sim.t
    p.stream(None)
    modes = []
    for _ in range(int(seconds / 0.02)):
        p.run(0.02)
        modes.append((p.sim.t - t_stop, p.sim.stacks[0].mode))
    return t_stop, modes


def test_offboard_loss_with_com_obl_rc_act_5_switches_to_hold_after_com_of_loss_t() -> None:
    p = _pilot(param_overrides={"COM_OBL_RC_ACT": 5})
    _airborne_offboard(p)
    t_stop, modes = _loss_mode_times(p, 3.0)
    t_hold = next(t for t, m in modes if m == HOLD)
    assert 1.0 <= t_hold <= 1.2
    cm = [tt - t_stop for tt, m in p.of_type("CURRENT_MODE", since=t_stop)
          if (m.custom_mode >> 16) & 0xFF == MAIN_AUTO]
    assert cm and 1.0 <= cm[0] <= 1.25
    gt = p.sim.ground_truth(0)
    assert gt.pos_map_m[2] == pytest.approx(2.0, abs=0.2)  # holds altitude


def test_offboard_loss_default_action_descends_level_drifts_and_disarms_on_landing() -> None:
    p = _pilot()
    _airborne_offboard(p, alt=2.5)
    start = p.sim.ground_truth(0).pos_map_m.copy()
    t_stop, modes = _loss_mode_times(p, 9.0)
    t_pos = next(t for t, m in modes if m == (MAIN_POSCTL, 0))
    assert 1.0 <= t_pos <= 1.2
    st = p.sim.stacks[0]
    assert not st.armed
    gt = p.sim.ground_truth(0)
    assert gt.landed and not gt.crashed
    drift = float(np.linalg.norm(gt.pos_map_m[:2] - start[:2]))
    assert 0.05 < drift < 1.5
    # Disarmed by the land detector: reference 6.9-7.1 s after the last setpoint (from 2.5 m).
    disarm_t = [tt - t_stop for tt, m in p.of_type("HEARTBEAT", since=t_stop)
                if not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED]
    assert disarm_t and 5.5 <= disarm_t[0] <= 8.5
    # After landing and disarm PX4 shows the last requested mode (OFFBOARD) again.
    assert st.mode == OFFBOARD


def test_changing_com_obl_rc_act_to_land_changes_the_failsafe_action() -> None:
    p = _pilot()
    _airborne_offboard(p)
    p.param_set("COM_OBL_RC_ACT", int_to_bytewise_float(4), PARAM_INT32)
    _, modes = _loss_mode_times(p, 1.5)
    assert modes[-1][1] == LAND


def test_integer_parameters_use_pxs_bytewise_float_encoding() -> None:
    p = _pilot()
    p.param_set("COM_OBL_RC_ACT", int_to_bytewise_float(5), PARAM_INT32)
    p.run(0.05)
    pv = p.last("PARAM_VALUE")
    assert pv.param_id == "COM_OBL_RC_ACT" and pv.param_type == PARAM_INT32
    assert pv.param_value == int_to_bytewise_float(5)
    assert p.sim.stacks[0].params["COM_OBL_RC_ACT"] == 5
    # A client that sends float(5) for an INT32 stores the bit pattern, as PX4 does.
    p.param_set("COM_OBL_RC_ACT", 5.0, PARAM_INT32)
    p.run(0.05)
    assert p.sim.stacks[0].params["COM_OBL_RC_ACT"] == 1084227584
    # REAL32 stays REAL32 (MAVSDK reads MIS_TAKEOFF_ALT like this).
    p.link.inject(M.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
    p.run(0.05)
    pv = p.last("PARAM_VALUE")
    assert pv.param_type == PARAM_REAL32 and pv.param_value == pytest.approx(2.5)


def test_set_message_interval_heartbeat_fails_and_other_rates_follow_the_request() -> None:
    p = _pilot()
    p.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100_000)
    p.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
    p.run(0.1)
    assert p.acks(M.MAV_CMD_SET_MESSAGE_INTERVAL) == [FAIL, ACC]
    t = p.sim.t
    p.run(2.0)
    rate = len(p.of_type("LOCAL_POSITION_NED", since=t)) / 2.0
    assert rate == pytest.approx(50.0, rel=0.05)
    assert len(p.of_type("ATTITUDE", since=t)) / 2.0 == pytest.approx(100.0, rel=0.05)  # default kept
    p.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    p.run(0.05)
    av = p.last("AUTOPILOT_VERSION")
    assert av is not None and av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def test_nav_land_is_accepted_and_unknown_commands_are_unsupported() -> None:
    p = _pilot()
    p.cmd(M.MAV_CMD_NAV_LAND)
    p.cmd(31999)
    p.run(0.05)
    assert p.acks(M.MAV_CMD_NAV_LAND) == [ACC]
    assert p.acks(31999) == [M.MAV_RESULT_UNSUPPORTED]


def test_heartbeat_uses_px4_encoding() -> None:
    p = _pilot()
    p.wait_ready()
    p.cmd(ARM, 1)
    p.run(1.1)
    hb = p.last("HEARTBEAT")
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (MAIN_AUTO << 16) | (SUB_LOITER << 24)
    assert hb.system_status == M.MAV_STATE_ACTIVE
