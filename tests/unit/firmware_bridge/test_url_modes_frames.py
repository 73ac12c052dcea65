"""URL grammar, mode maps, frame conversion, type masks and parameter encodings."""

import math
import struct

import pytest

from firmware_bridge import params
from firmware_bridge.errors import BridgeInputError
from firmware_bridge.frames import (
    MASK_POSITION,
    MASK_POSITION_YAW,
    MASK_VELOCITY,
    MapLocalFrame,
    MapSetpoint,
    yaw_enu_to_ned,
)
from firmware_bridge.modes import Autopilot, mode_command, mode_name
from firmware_bridge.url import parse_url
from swarmpilot.errors import InputError


@pytest.mark.parametrize(
    "url,kind,host,port",
    [
        ("udpin:0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
        ("udpout:127.0.0.1:14580", "udpout", "127.0.0.1", 14580),
        ("tcp:localhost:5760", "tcp", "localhost", 5760),
    ],
)
def test_network_urls_parse_into_kind_host_and_port(url, kind, host, port):
    u = parse_url(url)
    assert (u.kind, u.host, u.port) == (kind, host, port)
    assert u.pymavlink_device == url


def test_serial_url_carries_device_and_baud():
    u = parse_url("/dev/ttyACM0:921600")
    assert (u.kind, u.device, u.baud) == ("serial", "/dev/ttyACM0", 921600)


@pytest.mark.parametrize(
    "bad",
    [
        "",
        "udp:1.2.3.4:5",
        "udpin:14540",
        "udpin:host:99999",
        "/dev/ttyS0",
        "/dev/ttyS0:1234",
        "tcp:bad host:1",
        "serial0",
    ],
)
def test_bad_urls_raise_an_input_error_naming_the_url(bad):
    with pytest.raises(InputError):
        parse_url(bad)


def test_px4_modes_encode_main_and_sub_mode_into_custom_mode():
    hold = mode_command(Autopilot.PX4, "HOLD")
    assert hold.name == "AUTO.LOITER"
    assert hold.custom_mode == (3 << 24) | (4 << 16)
    assert (hold.param1, hold.param2, hold.param3) == (1.0, 4.0, 3.0)
    off = mode_command(Autopilot.PX4, "offboard", armed=True)
    assert off.custom_mode == 6 << 16 and off.param1 == 129.0
    assert mode_name(Autopilot.PX4, off.custom_mode) == "OFFBOARD"
    assert mode_name(Autopilot.PX4, (6 << 24) | (4 << 16)) == "AUTO.LAND"


def test_ardupilot_copter_modes_use_their_custom_mode_numbers():
    for name, number in [("GUIDED", 4), ("LOITER", 5), ("RTL", 6), ("LAND", 9), ("BRAKE", 17)]:
        mc = mode_command(Autopilot.ARDUPILOT, name)
        assert mc.custom_mode == number and mc.param2 == float(number)
        assert mode_name(Autopilot.ARDUPILOT, number) == name
    assert mode_command(Autopilot.ARDUPILOT, "offboard").name == "GUIDED"


@pytest.mark.parametrize(
    "ap,name",
    [
        (Autopilot.PX4, "AUTO"),
        (Autopilot.PX4, "FLY"),
        (Autopilot.ARDUPILOT, "OFFBORD"),
        (Autopilot.UNKNOWN, "HOLD"),
    ],
)
def test_unknown_modes_raise_input_errors(ap, name):
    with pytest.raises(BridgeInputError):
        mode_command(ap, name)


def test_map_enu_converts_to_local_ned_relative_to_the_spawn_point():
    frame = MapLocalFrame(origin_map_m=(2.0, 3.0, 0.0))
    # 1 m east, 2 m north, 1.5 m up of the spawn point -> north 2, east 1, down -1.5
    assert frame.map_to_ned((3.0, 5.0, 1.5)) == pytest.approx((2.0, 1.0, -1.5))
    assert frame.ned_to_map((2.0, 1.0, -1.5)) == pytest.approx((3.0, 5.0, 1.5))


def test_yaw_east_is_ninety_degrees_in_ned_and_north_is_zero():
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)
    assert yaw_enu_to_ned(math.pi) == pytest.approx(-math.pi / 2)


def test_rotated_local_frame_round_trips_points_vectors_and_yaw():
    frame = MapLocalFrame(origin_map_m=(1.0, -2.0, 0.5), local_yaw_in_map_rad=0.7)
    p = (4.0, 1.0, 2.0)
    assert frame.ned_to_map(frame.map_to_ned(p)) == pytest.approx(p)
    v = (0.3, -0.2, 0.1)
    assert frame.ned_vec_to_map(frame.map_vec_to_ned(v)) == pytest.approx(v)
    assert frame.yaw_ned_to_map(frame.yaw_map_to_ned(2.5)) == pytest.approx(2.5)
    # the map x axis seen from a local frame rotated +0.7 rad points 0.7 rad clockwise of local east
    d = frame.map_vec_to_ned((1.0, 0.0, 0.0))
    assert math.atan2(d[0], d[1]) == pytest.approx(-0.7)


def test_type_masks_match_the_standard_offboard_combinations():
    f = MapLocalFrame()
    assert f.to_local(MapSetpoint((0, 0, 1), 0.0)).type_mask == MASK_POSITION_YAW == 2552
    assert f.to_local(MapSetpoint((0, 0, 1))).type_mask == MASK_POSITION == 3576
    full = f.to_local(MapSetpoint((0, 0, 1), 0.0, (1, 0, 0), (0.1, 0, 0)))
    assert full.type_mask == 2048
    assert full.vel_ned_m_s == pytest.approx((0.0, 1.0, 0.0)) and full.acc_ned_m_s2 == pytest.approx(
        (0.0, 0.1, 0.0)
    )
    assert MASK_VELOCITY == 3527


def test_holding_setpoint_keeps_position_and_yaw_and_zeroes_velocity():
    sp = MapLocalFrame().to_local(MapSetpoint((1, 2, 3), 0.5, (1, 1, 0), (0.2, 0, 0)))
    h = sp.holding()
    assert h.pos_ned_m == sp.pos_ned_m and h.yaw_ned_rad == sp.yaw_ned_rad
    assert h.vel_ned_m_s == (0, 0, 0) and h.acc_ned_m_s2 == (0, 0, 0)
    assert h.type_mask == 2048  # velocity and acceleration are used (as zero), yaw too


@pytest.mark.parametrize(
    "kw",
    [
        dict(pos_map_m=(0, 0)),
        dict(pos_map_m=(0, 0, math.nan)),
        dict(pos_map_m=(0, 0, 1), yaw_map_rad=math.inf),
        dict(pos_map_m=(0, 0, 1), vel_map_m_s=("a", 0, 0)),
    ],
)
def test_malformed_setpoints_raise_input_errors(kw):
    with pytest.raises(InputError):
        MapSetpoint(**kw)


def test_px4_integer_params_travel_bytewise_and_ardupilot_ones_as_floats():
    wire = params.encode(Autopilot.PX4, 5, params.INT32)
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 5
    assert params.decode(Autopilot.PX4, wire, params.INT32) == 5
    assert params.encode(Autopilot.ARDUPILOT, 7, params.INT8) == 7.0
    assert params.decode(Autopilot.PX4, 1.5, params.REAL32) == 1.5


def test_scalar_frame_conversions_agree_with_the_geometry_package():
    import numpy as np

    from firmware_bridge import frames as fb
    from swarmpilot.geometry import frames as geo

    rng = np.random.default_rng(3)
    for v in rng.normal(scale=5.0, size=(200, 3)):
        assert fb.enu_to_ned(v) == pytest.approx(tuple(geo.enu_to_ned(v)), abs=1e-12)
        assert fb.ned_to_enu(list(v)) == pytest.approx(tuple(geo.ned_to_enu(v)), abs=1e-12)
    for a in np.concatenate([rng.uniform(-20.0, 20.0, 200), [-math.pi, math.pi, 0.0, 3 * math.pi]]):
        assert fb.wrap_pi(a) == pytest.approx(geo.wrap_angle_rad(a), abs=1e-12)
        assert -math.pi <= fb.wrap_pi(a) < math.pi
        assert fb.yaw_enu_to_ned(a) == pytest.approx(geo.yaw_enu_to_ned(a), abs=1e-12)
        assert fb.yaw_ned_to_enu(a) == pytest.approx(geo.yaw_ned_to_enu(a), abs=1e-12)


@pytest.mark.parametrize("bad", [(1.0, 2.0), (1.0, float("nan"), 0.0), (0.0, 0.0, float("inf"))])
def test_scalar_frame_conversions_reject_wrong_lengths_and_non_finite_values(bad):
    from firmware_bridge import frames as fb
    from swarmpilot.geometry.shapes import GeometryError

    with pytest.raises(GeometryError):
        fb.ned_to_enu(bad)
