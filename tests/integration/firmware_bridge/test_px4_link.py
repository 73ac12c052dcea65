"""The bridge against the simulated PX4 on the ground: detection, preflight, denied commands, signing."""

from __future__ import annotations

import struct

import pytest

from firmware_bridge import Autopilot, Bridge, CommandDenied, HeartbeatTimeout, _mav

INSTANCE = 10  # the px4_ground fixture


@pytest.fixture
def px4(px4_ground):
    return px4_ground


def test_bridge_detects_px4_with_its_firmware_version_and_receives_requested_telemetry(px4, tools) -> None:
    with tools.connect(px4) as b:
        assert b.autopilot is Autopilot.PX4
        assert b.link.target_system == INSTANCE + 1
        assert b.info.firmware_version == "1.16.0"
        assert b.mode == "AUTO.LOITER" and not b.armed  # PX4 boots into Hold without RC
        assert b.rate_requests["LOCAL_POSITION_NED"] == "ok"
        assert b.telemetry.wait_for(lambda: b.position_map_m() is not None, 10.0)
        pos = b.position_map_m()
        assert pos[0] == pytest.approx(3.0, abs=0.1) and pos[1] == pytest.approx(3.0, abs=0.1)
        h = b.health()
        assert h.heartbeat_age_s < 5.0 and h.bad == 0
        assert h.rates_hz.get("ATTITUDE", 0.0) > 0 and h.rates_hz.get("HIGHRES_IMU", 0.0) > 0


def test_preflight_sets_and_verifies_com_obl_rc_act_in_px4_bytewise_encoding(px4, tools) -> None:
    with tools.connect(px4, offboard_loss_action="land") as b:
        assert b.preflight() == {"COM_OBL_RC_ACT": 4.0}
        assert b.get_param("COM_OBL_RC_ACT") == 4.0
    with tools.connect(px4, offboard_loss_action="hold") as b:
        assert b.preflight() == {"COM_OBL_RC_ACT": 5.0}
        # On the wire the float field carries the int32's bytes, not float(5).
        mav = _mav.mavlink()
        with b.link.subscribe(lambda m: m.get_type() == "PARAM_VALUE") as sub:
            b.link.send(
                mav.MAVLink_param_request_read_message(b.link.target_system, 1, b"COM_OBL_RC_ACT", -1)
            )
            m = sub.get(10.0)
        assert m is not None and m.param_type == mav.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 5


def test_a_denied_mode_change_raises_a_typed_error_carrying_mav_result_and_command(px4, tools) -> None:
    with tools.connect(px4) as b:
        with pytest.raises(CommandDenied) as exc:
            b.set_mode("POSCTL")  # PX4 without RC cannot run Position mode
        assert exc.value.command == 176
        assert exc.value.result == 1 and exc.value.result_name == "TEMPORARILY_REJECTED"
        assert exc.value.temporary
        assert b.mode == "AUTO.LOITER"


def test_with_signing_enabled_the_unsigned_autopilot_is_never_heard_and_its_packets_are_counted(
    px4, tools
) -> None:
    b = Bridge(tools.config(px4, signing_key_hex="ab" * 32, heartbeat_timeout_s=6.0))
    with pytest.raises(HeartbeatTimeout):
        b.connect()
    h = b.health()
    assert h.received == 0
    assert h.signature_rejected > 0 and h.bad == h.signature_rejected
