"""Message codec: round trips, validation, and the decoder's drop-and-count behaviour."""

from __future__ import annotations

import math

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmpilot.comms import codec
from swarmpilot.comms.codec import Decoder, DropCounters, encode
from swarmpilot.comms.messages import (
    MAX_SEGMENTS,
    MESSAGE_TYPES,
    Command,
    CommandAck,
    EpochReport,
    LeaderTrajectory,
    MigrationMsg,
    Mission,
    Obstacle,
    ObstacleRemoval,
    SegmentMsg,
    ShapeMsg,
    SlotMsg,
    VehicleState,
)
from swarmpilot.errors import InputError

T = 1.8e9  # a plausible wall-clock time


def shape() -> ShapeMsg:
    return ShapeMsg(followers=(SlotMsg(1, 0.5, 0.4, 0.0), SlotMsg(2, 0.5, -0.4, 0.1)), lateral_scale=0.8)


def state(**kw) -> VehicleState:
    base = dict(id=3, t_s=T, pos_map_m=(1.0, 2.0, 1.5), vel_map_m_s=(0.1, 0.0, -0.2), yaw_rad=0.3,
                pos_cov_m2=((0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.02)), lifecycle="mission",
                mode="OFFBOARD", armed=True, battery_v=15.2, battery_frac=0.7, health=("flow_low",),
                leader_id="gcs", leader_epoch=4, formation_error_m=0.05)
    base.update(kw)
    return VehicleState(**base)


def trajectory(**kw) -> LeaderTrajectory:
    seg = tuple(SegmentMsg(0.2, 0.5, 0.0, 0.1 * i, 0.0) for i in range(5))
    seg += (SegmentMsg(1.0, 0.0, 0.0, 0.0, 0.5),)
    mig = (MigrationMsg(5, T + 1.0, 0.5),)
    base = dict(epoch=2, seq=7, planner_id="gcs", planner_priority=0, t0_s=T,
                start_pos_map_m=(0.0, 0.0, 1.5), start_heading_rad=0.0, start_v_h_m_s=0.3, dt_s=0.2,
                segments=seg, shape=shape(), migration_radius_m=0.9, migrations=mig)
    base.update(kw)
    return LeaderTrajectory(**base)


def obstacle_box() -> Obstacle:
    return Obstacle(id="wall-a", source="map", origin="gcs", t_s=T,
                    box_min_m=(2, 0, 0), box_max_m=(2.2, 6, 3))


def obstacle_poly() -> Obstacle:
    return Obstacle(id="rock", source="sensed", origin="2", t_s=T,
                    vertices_m=((5, 5, 0), (6, 5, 0), (5.5, 6, 0), (5.5, 5.5, 2)))


def mission() -> Mission:
    return Mission(name="corridor", issuer="gcs", t_s=T, start_pos_map_m=(1, 5, 1.5), start_yaw_rad=0.0,
                   target_pos_map_m=(18, 5, 1.5), target_radius_m=0.5, shape=shape(),
                   world_ref="config/worlds/corridor.yaml", bounds_min_m=(0, 0, 0), bounds_max_m=(20, 10, 3),
                   obstacles=(obstacle_box(), obstacle_poly()), sensing_range_m=2.0, planner={"c1": 2.0})


SAMPLES = [state(), trajectory(), obstacle_box(), obstacle_poly(), mission(),
           ObstacleRemoval(id="rock", origin="2", t_s=T),
           Command(kind="land", target="all", request_id="abc123", issuer="gcs", t_s=T),
           CommandAck(request_id="abc123", vehicle_id=2, result="rejected", reason="not armed",
                      lifecycle="ready", t_s=T),
           EpochReport(node="3", max_epoch=7, leader_id="gcs", leader_epoch=7)]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_every_message_type_round_trips_through_the_codec(msg):
    counters = DropCounters()
    out = Decoder(type(msg), counters).decode(encode(msg))
    assert out == msg
    assert counters.accepted() == {msg.KIND: 1}
    assert counters.total_dropped == 0


def test_every_message_type_has_a_sample_and_a_distinct_kind_tag():
    assert {type(m) for m in SAMPLES} == set(MESSAGE_TYPES)
    assert len({c.KIND for c in MESSAGE_TYPES}) == len(MESSAGE_TYPES)
    assert all(c.SCHEMA_VERSION >= 1 for c in MESSAGE_TYPES)


def test_vehicle_state_encoding_is_compact():
    # Array-like: no field names on the wire, so well under the same message as a named map.
    named = msgspec.msgpack.encode(msgspec.structs.asdict(state()))
    assert len(encode(state())) < 0.7 * len(named)
    assert len(encode(state())) < 256


def test_a_wrong_schema_version_is_dropped_and_counted():
    counters = DropCounters()
    bad = msgspec.msgpack.encode((VehicleState.KIND, VehicleState.SCHEMA_VERSION + 1, state()))
    assert Decoder(VehicleState, counters).decode(bad) is None
    assert counters.by_reason() == {codec.VERSION: 1}


def test_a_message_of_another_type_is_dropped_as_wrong_kind():
    counters = DropCounters()
    assert Decoder(VehicleState, counters).decode(encode(obstacle_box())) is None
    assert counters.by_reason() == {codec.WRONG_KIND: 1}


def test_an_oversized_payload_is_dropped_before_decoding():
    counters = DropCounters()
    dec = Decoder(VehicleState, counters, max_bytes=300)
    assert dec.decode(encode(state()) + b"\x00" * 300) is None
    assert counters.by_reason() == {codec.OVERSIZED: 1}


def test_an_oversized_trajectory_is_dropped_with_the_default_limit():
    counters = DropCounters()
    many = tuple(SegmentMsg(0.2, 0.5, 0.0, 0.0) for _ in range(MAX_SEGMENTS))
    data = encode(trajectory(segments=many, migrations=()))
    assert len(data) < codec.DEFAULT_MAX_BYTES  # the longest allowed plan fits
    assert Decoder(LeaderTrajectory, counters, max_bytes=len(data) - 1).decode(data) is None
    assert counters.by_reason() == {codec.OVERSIZED: 1}


def test_a_sample_from_a_sender_outside_the_roster_is_dropped():
    counters = DropCounters()
    dec = Decoder(VehicleState, counters, roster={"1", "2", "gcs"})
    assert dec.decode(encode(state(id=3))) is None
    assert dec.decode(encode(state(id=2))) == state(id=2)
    assert counters.by_reason() == {codec.UNKNOWN_SENDER: 1}


def test_a_failed_key_check_counts_as_key_mismatch():
    counters = DropCounters()
    assert Decoder(VehicleState, counters).decode(encode(state(id=3)), lambda m: m.id == 4) is None
    assert counters.by_reason() == {codec.KEY_MISMATCH: 1}


@pytest.mark.parametrize("field,value", [
    ("pos_map_m", (math.nan, 0.0, 0.0)),
    ("vel_map_m_s", (0.0, math.inf, 0.0)),
    ("yaw_rad", -math.inf),
    ("battery_frac", 1.5),
    ("lifecycle", "flying"),
    ("id", 0),
    ("pos_cov_m2", ((-1.0, 0, 0), (0, 1, 0), (0, 0, 1))),
    ("t_s", -1.0),
])
def test_non_finite_or_out_of_range_fields_are_refused_when_built_and_when_decoded(field, value):
    with pytest.raises(InputError, match=field.split("_")[0]):
        state(**{field: value})
    # The same values forged on the wire: decoded, validated, dropped as invalid.
    fields = list(msgspec.structs.astuple(state()))
    fields[VehicleState.__struct_fields__.index(field)] = value
    forged = msgspec.msgpack.encode((VehicleState.KIND, VehicleState.SCHEMA_VERSION, fields))
    counters = DropCounters()
    assert Decoder(VehicleState, counters).decode(forged) is None
    assert counters.by_reason() == {codec.INVALID: 1}


def test_trajectory_validation_rejects_bad_segments_and_migration_lists():
    with pytest.raises(InputError, match="duration_s"):
        SegmentMsg(-0.1, 0.5, 0.0, 0.0)
    with pytest.raises(InputError, match="v_h_m_s"):
        SegmentMsg(0.2, -0.5, 0.0, 0.0)
    with pytest.raises(InputError, match="turn needs"):
        SegmentMsg(0.2, 0.5, 0.0, 0.0, 0.3)  # as formation.LeaderSegment: turn only when stopped
    with pytest.raises(InputError, match="segments"):
        trajectory(segments=(), migrations=())
    with pytest.raises(InputError, match="migrations"):
        trajectory(migrations=(MigrationMsg(99, T, 0.5),))  # out of range
    with pytest.raises(InputError, match="migrations"):
        trajectory(migrations=())  # segment 5 turns but is not listed
    with pytest.raises(InputError, match="differs"):
        trajectory(migrations=(MigrationMsg(5, T + 1.0, 0.4),))
    with pytest.raises(InputError, match="p_m"):
        SlotMsg(1, 0.0, 0.4, 0.0)  # a follower sits behind the leader
    with pytest.raises(InputError, match="followers"):
        ShapeMsg(followers=())
    with pytest.raises(InputError, match="epoch"):
        trajectory(epoch=0)
    with pytest.raises(InputError, match="duplicate"):
        ShapeMsg(followers=(SlotMsg(1, 0.5, 0.4, 0.0), SlotMsg(1, 0.5, -0.4, 0.0)))


def test_obstacle_needs_exactly_one_shape_with_positive_box_extent():
    with pytest.raises(InputError, match="exactly one"):
        Obstacle(id="x", source="map", origin="gcs", t_s=T)
    with pytest.raises(InputError, match="exceed"):
        Obstacle(id="x", source="map", origin="gcs", t_s=T, box_min_m=(0, 0, 0), box_max_m=(1, 0, 1))
    with pytest.raises(InputError, match="obstacle id"):
        Obstacle(id="a/b", source="map", origin="gcs", t_s=T, box_min_m=(0, 0, 0), box_max_m=(1, 1, 1))
    assert len(obstacle_box().vertices_map_m()) == 8


def test_command_target_must_be_all_or_a_vehicle_id():
    with pytest.raises(InputError, match="target"):
        Command(kind="land", target="everyone", request_id="r1", issuer="gcs", t_s=T)
    with pytest.raises(InputError, match="kind"):
        Command(kind="flip", target="1", request_id="r1", issuer="gcs", t_s=T)  # type: ignore[arg-type]


def test_trajectory_duration_and_end_time():
    tr = trajectory()
    assert tr.duration_s == pytest.approx(5 * 0.2 + 1.0)
    assert tr.t_end_s == pytest.approx(T + 2.0)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=2048))
def test_random_bytes_are_dropped_and_counted_never_raised(data):
    for cls in MESSAGE_TYPES:
        counters = DropCounters()
        out = Decoder(cls, counters).decode(data)
        if out is None:
            assert counters.total_dropped == 1
        else:  # astronomically unlikely, but then it must be a valid message
            assert isinstance(out, cls)


_json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**63 - 1) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=30)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(MESSAGE_TYPES), _json_like)
def test_well_framed_envelopes_with_random_bodies_never_raise(cls, body):
    counters = DropCounters()
    data = msgspec.msgpack.encode((cls.KIND, cls.SCHEMA_VERSION, body))
    out = Decoder(cls, counters).decode(data)
    assert out is None or isinstance(out, cls)
    assert counters.total_dropped == (1 if out is None else 0)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2000), st.integers(0, 255))
def test_corrupting_one_byte_of_a_valid_trajectory_never_raises(pos, value):
    data = bytearray(encode(trajectory()))
    data[pos % len(data)] = value
    counters = DropCounters()
    out = Decoder(LeaderTrajectory, counters).decode(bytes(data))
    assert out is None or isinstance(out, LeaderTrajectory)
