"""Map replica merging, and loading the shipped Zenoh configuration files."""

from __future__ import annotations

import json

import pytest

from swarmpilot.comms.mapstore import MapStore
from swarmpilot.comms.messages import Obstacle, ObstacleRemoval
from swarmpilot.comms.zconfig import SHIPPED, free_tcp_ports, load_zenoh_config, loopback_overrides
from swarmpilot.errors import ConfigError


def box(oid: str, t: float, x: float = 0.0) -> Obstacle:
    return Obstacle(id=oid, source="sensed", origin="1", t_s=t, box_min_m=(x, 0, 0), box_max_m=(x + 1, 1, 1))


def test_newer_put_replaces_and_older_put_is_ignored():
    m = MapStore()
    assert m.put(box("a", 10.0))
    assert m.put(box("a", 11.0, x=5))
    assert not m.put(box("a", 10.5, x=9))
    assert m.get("a").box_min_m[0] == 5


def test_a_removal_is_a_tombstone_that_stale_snapshots_cannot_undo():
    m = MapStore()
    m.put(box("a", 10.0))
    assert m.remove(ObstacleRemoval(id="a", origin="gcs", t_s=12.0))
    stale = MapStore()
    stale.put(box("a", 10.0))
    m.merge(stale)
    assert m.get("a") is None
    assert m.put(box("a", 13.0))  # re-added later: back
    assert len(m) == 1


def test_merging_two_replicas_gives_the_same_map_in_either_order():
    a, b = MapStore(), MapStore()
    a.put(box("x", 1.0))
    a.put(box("y", 2.0))
    b.put(box("y", 3.0, x=4))
    b.remove(ObstacleRemoval(id="x", origin="2", t_s=1.5))
    ab, ba = MapStore(), MapStore()
    ab.merge(a)
    ab.merge(b)
    ba.merge(b)
    ba.merge(a)
    assert ab.obstacles() == ba.obstacles() == [box("y", 3.0, x=4)]


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_every_shipped_zenoh_config_loads(name):
    conf = load_zenoh_config(name)
    mode = json.loads(conf.get_json("mode"))
    assert mode == {"peer": "peer", "router-client": "client", "zenohd": "router", "tls": "peer"}[name]
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1000


def test_tls_config_has_mtls_and_deny_by_default_access_control():
    conf = load_zenoh_config("tls")
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True
    assert tls["root_ca_certificate"].endswith("ca.pem")
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"


def test_overrides_set_fixed_loopback_endpoints_without_multicast():
    conf = load_zenoh_config("peer", loopback_overrides(17447, [17448]))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:17447"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:17448"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_bad_files_and_overrides_give_one_line_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_zenoh_config(tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "peer", bogus_key: 1 }')
    with pytest.raises(ConfigError, match="bogus_key") as info:
        load_zenoh_config(bad)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="override no/such"):
        load_zenoh_config("peer", {"no/such": 1})


def test_free_ports_are_distinct_and_in_range():
    ports = free_tcp_ports(3)
    assert len(set(ports)) == 3 and all(17400 <= p < 17500 for p in ports)


def test_the_map_revision_counts_changes_and_not_ignored_updates():
    m = MapStore()
    assert m.revision == 0
    assert m.put(box("a", 10.0))
    assert not m.put(box("a", 10.0)) and not m.put(box("a", 9.0))  # the same, older: no change
    assert m.revision == 1
    assert m.remove(ObstacleRemoval(id="a", origin="gcs", t_s=12.0))
    assert not m.remove(ObstacleRemoval(id="b", origin="gcs", t_s=12.0))  # nothing there to remove
    assert m.revision == 2
