"""The bridge's command, mode, parameter and signing protocol against a scripted MAVLink peer."""

import os
import struct
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

from firmware_bridge import Autopilot, CommandDenied, CommandTimeout, MapSetpoint  # noqa: E402
from firmware_bridge.errors import HeartbeatTimeout, ModeNotConfirmed  # noqa: E402
from firmware_bridge.telemetry import LocalPosition  # noqa: E402

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


def test_connect_detects_px4_reads_firmware_and_sends_our_onboard_heartbeat(peer_factory, bridge_factory):
    peer = peer_factory()
    with bridge_factory(peer) as b:
        assert b.autopilot is Autopilot.PX4
        assert b.info.firmware_version == "1.16.0"
        assert b.mode == "AUTO.LOITER" and not b.armed
        assert b.link.source_system == 1  # adopted the vehicle's system id
        time.sleep(0.3)
        hb = peer.heartbeats_from_bridge[-1]
        assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and hb.get_srcComponent() == 191
        assert hb.get_header().mlen >= 0 and hb._header.srcSystem == 1
        assert b.telemetry.wait_for(lambda: b.telemetry.latest(LocalPosition) is not None, 1.0)
        assert b.position_map_m() == pytest.approx((2.0, 1.0, 3.0))


def test_constructing_does_no_io_and_connect_times_out_without_an_autopilot(bridge_factory, peer_factory):
    peer = peer_factory()
    peer.stop()  # nobody answers on that port
    b = bridge_factory(peer, heartbeat_timeout_s=0.3)
    assert not b.link.is_open
    with pytest.raises(HeartbeatTimeout):
        b.connect()
    assert not b.link.is_open


def test_lost_command_is_resent_with_increasing_confirmation(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[ARM] = ["drop", "drop", [0]]
    with bridge_factory(peer) as b:
        b.arm()
        assert b.armed
    arms = [c for c in peer.commands if c.command == ARM]
    assert [c.confirmation for c in arms] == [0, 1, 2]


def test_command_with_no_answer_raises_command_timeout(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[ARM] = ["drop"] * 20
    with bridge_factory(peer, command_timeout_s=0.8, command_retry_s=0.25) as b:
        with pytest.raises(CommandTimeout) as ei:
            b.arm()
        assert isinstance(ei.value, TimeoutError) and ei.value.attempts >= 3


def test_denied_arm_raises_command_denied_with_result_and_statustext(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[ARM] = [[1]]
    peer.statustext_on_deny = "Arming denied: Resolve system health failures first"
    with bridge_factory(peer) as b:
        with pytest.raises(CommandDenied) as ei:
            b.arm()
    err = ei.value
    assert isinstance(err, RuntimeError)
    assert (err.command, err.result, err.result_name, err.temporary) == (ARM, 1, "TEMPORARILY_REJECTED", True)
    assert "health failures" in err.text and "TEMPORARILY_REJECTED" in str(err)


def test_arm_retries_a_refusal_while_the_vehicle_gets_ready(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[ARM] = [[1], [1], [0]]
    with bridge_factory(peer) as b:
        b.arm(retry_denied_for_s=3.0)
        assert b.armed


def test_px4_double_ack_with_a_late_refusal_is_a_denied_mode_change(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[SET_MODE] = [[0, 1]]  # MAVLink layer ACCEPTED, commander TEMPORARILY_REJECTED
    with bridge_factory(peer) as b:
        with pytest.raises(CommandDenied) as ei:
            b.set_mode("OFFBOARD")
        assert ei.value.result == 1 and b.mode == "AUTO.LOITER"


def test_mode_change_is_confirmed_from_current_mode_or_heartbeat(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[SET_MODE] = [[0, 0]]
    with bridge_factory(peer) as b:
        b.set_mode("AUTO.LAND")
        assert b.mode == "AUTO.LAND"
        assert peer.custom_mode == (6 << 24) | (4 << 16)


def test_accepted_mode_that_never_shows_raises_mode_not_confirmed(peer_factory, bridge_factory):
    peer = peer_factory()
    peer.script[SET_MODE] = [[0]]
    with bridge_factory(peer, mode_timeout_s=0.6) as b:
        peer._apply = lambda m: None  # acknowledges but never changes mode
        with pytest.raises(ModeNotConfirmed):
            b.set_mode("OFFBOARD")


def test_ardupilot_mode_numbers_go_in_param2(peer_factory, bridge_factory):
    peer = peer_factory(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode=5)
    with bridge_factory(peer) as b:
        assert b.autopilot is Autopilot.ARDUPILOT and b.mode == "LOITER"
        b.set_mode("GUIDED")
        assert b.mode == "GUIDED"
    cmd = [c for c in peer.commands if c.command == SET_MODE][-1]
    assert (cmd.param1, cmd.param2) == (1.0, 4.0)


def test_px4_preflight_sets_offboard_loss_to_hold_in_bytewise_encoding(peer_factory, bridge_factory):
    peer = peer_factory()
    with bridge_factory(peer) as b:
        assert b.preflight() == {"COM_OBL_RC_ACT": 5.0}
    raw, ptype = peer.params["COM_OBL_RC_ACT"]
    assert ptype == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", raw))[0] == 5


def test_ardupilot_preflight_sets_gcs_failsafe_to_brake_or_land(peer_factory, bridge_factory):
    peer = peer_factory(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode=5)
    with bridge_factory(peer, offboard_loss_action="land") as b:
        assert b.preflight() == {"MAV_GCS_SYSID": 1.0, "FS_GCS_ENABLE": 5.0}  # ArduPilot 4.7 name
    assert peer.params["FS_GCS_ENABLE"][0] == 5.0
    assert peer.params["MAV_GCS_SYSID"][0] == 1.0


def test_ardupilot_before_4_7_gets_its_gcs_id_as_sysid_mygcs(peer_factory, bridge_factory):
    peer = peer_factory(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode=5)
    peer.param_names = {"SYSID_MYGCS", "FS_GCS_ENABLE"}
    with bridge_factory(peer, offboard_loss_action="hold") as b:
        assert b.preflight() == {"SYSID_MYGCS": 1.0, "FS_GCS_ENABLE": 7.0}
    assert "MAV_GCS_SYSID" not in peer.params


def test_setpoints_stream_in_local_ned_with_the_right_mask(peer_factory, bridge_factory):
    from firmware_bridge import MapLocalFrame

    peer = peer_factory()
    with bridge_factory(peer, frame=MapLocalFrame((10.0, 5.0, 0.0))) as b:
        b.set_setpoint(MapSetpoint((11.0, 7.0, 1.5), 0.0))
        b.streamer.start()
        time.sleep(0.4)
    assert len(peer.setpoints) >= 6
    m = peer.setpoints[-1][1]
    assert (m.x, m.y, m.z) == pytest.approx((2.0, 1.0, -1.5))
    assert m.type_mask == 2552 and m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert m.yaw == pytest.approx(1.5707963, abs=1e-6)


def test_malformed_traffic_is_dropped_and_counted_and_the_link_keeps_working(peer_factory, bridge_factory):
    peer = peer_factory()
    with bridge_factory(peer) as b:
        before = b.health().bad
        peer.send_raw(b"\x00\x01garbage that is not mavlink\xff")
        good = bytearray(peer.mav.heartbeat_encode(2, 12, 0, 0, 3).pack(peer.mav))
        good[-1] ^= 0xFF  # break the CRC
        peer.send_raw(bytes(good))
        peer.send_raw(b"\xfd\x09")  # truncated header
        time.sleep(0.3)
        assert b.health().bad >= before + 2
        assert b.link.rx_errors == 0
        b.arm()  # still talking
        assert b.armed


def test_signed_link_rejects_unsigned_traffic_and_talks_to_a_signed_peer(peer_factory, bridge_factory):
    key = bytes(range(32))
    unsigned_peer = peer_factory()
    b = bridge_factory(unsigned_peer, signing_key_hex=key.hex(), heartbeat_timeout_s=0.8)
    with pytest.raises(HeartbeatTimeout):
        b.connect()  # every unsigned HEARTBEAT was rejected
    assert b.health().signature_rejected > 0
    signed_peer = peer_factory(signing_key=key)
    with bridge_factory(signed_peer, signing_key_hex=key.hex()) as b2:
        b2.arm()
        assert b2.armed
        time.sleep(0.2)
        assert b2.health().signature_rejected == 0
    assert all(hb.get_signed() for hb in signed_peer.heartbeats_from_bridge)
