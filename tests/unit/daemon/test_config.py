"""The daemon configuration file: shipped examples load, bad files fail with one line naming the field."""

from pathlib import Path

import pytest

from swarmpilot.comms.messages import LIFECYCLE_STATES
from swarmpilot.daemon.config import daemon_config_from_mapping, load_daemon_config
from swarmpilot.daemon.lifecycle import WIRE_NAME, State
from swarmpilot.daemon.main import main
from swarmpilot.errors import ConfigError

ROOT = Path(__file__).resolve().parents[3]
VEHICLE = {"version": 1, "id": 3, "mavlink": {"url": "udpin:127.0.0.1:14560"},
           "frame": {"origin_map_m": [0.7, 1.4, 0.0]}}


@pytest.mark.parametrize("name", ["vehicle-example", "sitl-vehicle-1", "gcs-planner"])
def test_every_shipped_daemon_config_loads(name):
    cfg = load_daemon_config(ROOT / "config" / "daemon" / f"{name}.yaml")
    if cfg.is_vehicle:
        assert cfg.bridge_config().frame.origin_map_m == tuple(cfg.frame.origin_map_m)
    assert cfg.comms_config().swarm == "default"


def test_a_vehicle_config_derives_bridge_and_zenoh_settings():
    cfg = daemon_config_from_mapping({**VEHICLE, "zenoh": {"listen": ["tcp/127.0.0.1:17510"],
                                                           "multicast": False, "lease_ms": 1000},
                                      "planner": {"candidate": True, "priority": 7}}, "v.yaml")
    assert cfg.node_id == "3" and cfg.vehicle_id == 3
    assert cfg.zenoh_overrides() == {"listen/endpoints": ["tcp/127.0.0.1:17510"],
                                     "scouting/multicast/enabled": False, "transport/link/tx/lease": 1000}
    bc = cfg.bridge_config()
    assert bc.url == "udpin:127.0.0.1:14560" and bc.offboard_loss_action == "hold"
    assert cfg.follower.rate_hz >= 20.0


@pytest.mark.parametrize("change, message", [
    ({"frame": None}, "v.yaml: frame: required with a mavlink section"),
    ({"id": "abc"}, "v.yaml: id: a vehicle (with a mavlink section) needs an integer id"),
    ({"mavlink": {"url": "serial"}}, "v.yaml: mavlink: MAVLink URL 'serial'"),
    ({"follower": {"rate_hz": 10.0}}, "v.yaml: follower.rate_hz: must be >= 20.0, got 10.0"),
    ({"follower": {"stale_after_s": "1"}}, "v.yaml: follower.stale_after_s: must be a number, got str"),
    ({"planner": {"priority": 1000}}, "v.yaml: planner.priority: must be <= 999, got 1000"),
    ({"perception": {"source": "sitl_udp"}}, "v.yaml: perception.port: required with source sitl_udp"),
    ({"zenoh": {"config": "nowhere.json5"}}, "v.yaml: zenoh.config: file 'nowhere.json5' not found"),
    ({"swarm": "a/b"}, "v.yaml: swarm: 'a/b' is not a valid name"),
    ({"colour": "red"}, "v.yaml: colour: unknown key"),
])
def test_bad_vehicle_configs_fail_with_one_line_naming_the_field(change, message):
    data = {k: v for k, v in {**VEHICLE, **change}.items() if v is not None}
    with pytest.raises(ConfigError) as exc:
        daemon_config_from_mapping(data, "v.yaml")
    assert str(exc.value).startswith(message)
    assert "\n" not in str(exc.value)


def test_a_config_without_mavlink_is_a_planner_candidate_only():
    cfg = daemon_config_from_mapping({"version": 1, "id": "gcs", "planner": {"candidate": True}}, "g.yaml")
    assert not cfg.is_vehicle and cfg.vehicle_id is None and cfg.node_id == "gcs"
    with pytest.raises(ConfigError, match="g.yaml: planner.candidate: a node without a mavlink section"):
        daemon_config_from_mapping({"version": 1, "id": "gcs"}, "g.yaml")
    with pytest.raises(ConfigError, match="id: a planner-only node needs a text id"):
        daemon_config_from_mapping({"version": 1, "id": 4, "planner": {"candidate": True}}, "g.yaml")


def test_swarmpilotd_check_validates_and_a_broken_file_exits_2_with_one_line(tmp_path, capsys):
    assert main(["--config", str(ROOT / "config/daemon/sitl-vehicle-1.yaml"), "--check"]) == 0
    assert "vehicle 1 on udpin:127.0.0.1:14540" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nid: 1\nmavlink: {url: 'udpin:127.0.0.1:14540'}\n"
                   "frame: {origin_map_m: [0, 0]}\n")
    assert main(["--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("bad.yaml: frame.origin_map_m: must have at least 3 elements, got 2")
    assert len(err.splitlines()) == 1


def test_every_lifecycle_state_has_a_wire_name_the_messages_accept():
    assert set(WIRE_NAME) == set(State)
    assert set(WIRE_NAME.values()) <= set(LIFECYCLE_STATES)


def test_check_also_builds_the_zenoh_configuration_and_reports_a_bad_endpoint(tmp_path, capsys):
    bad = tmp_path / "z.yaml"
    bad.write_text("version: 1\nid: gcs\nplanner: {candidate: true}\nzenoh: {listen: ['nonsense']}\n")
    assert main(["--config", str(bad), "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert "z.yaml: zenoh: " in err and len(err.splitlines()) == 1


def test_imu_and_flow_streams_are_requested_only_for_the_onboard_filter_that_reads_them():
    def rates(source):
        cfg = daemon_config_from_mapping({**VEHICLE, "estimation": {"source": source}}, "v.yaml")
        return dict(cfg.bridge_config().rates_hz)

    kf = rates("onboard_kf")
    assert kf["HIGHRES_IMU"] == 50.0 and kf["OPTICAL_FLOW_RAD"] == 20.0 and kf["DISTANCE_SENSOR"] == 20.0
    for source in ("autopilot", "autopilot_fix"):
        r = rates(source)
        assert r["HIGHRES_IMU"] == 0.0 and r["RAW_IMU"] == 0.0 and r["OPTICAL_FLOW_RAD"] == 0.0
        assert r["DISTANCE_SENSOR"] == 5.0
        assert r["LOCAL_POSITION_NED"] == kf["LOCAL_POSITION_NED"] and r["ATTITUDE"] == kf["ATTITUDE"]
