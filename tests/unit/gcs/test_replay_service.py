"""replay on a synthetic flight log (docs/daemon.md schema) and service install into temporary dirs."""

from __future__ import annotations

import json

import pytest

from swarmpilot.gcs.cli import main
from swarmpilot.gcs.flightlog import read_flight_log, tick_series

T = 1.8e9


def _write_log(path, vid=2):
    recs = [
        {"v": 1, "t_s": T - 10, "type": "start", "node_id": "old"},
        {
            "v": 1,
            "t_s": T,
            "type": "start",
            "node_id": str(vid),
            "vehicle_id": vid,
            "config": "x.yaml",
            "pid": 1,
            "candidate": False,
            "priority": 100,
            "origin_map_m": [0, 0, 0],
        },
        {
            "v": 1,
            "t_s": T + 0.1,
            "type": "transition",
            "from": "ready",
            "event": "cmd_takeoff",
            "to": "takeoff",
        },
        {
            "v": 1,
            "t_s": T + 0.2,
            "type": "transition",
            "from": "takeoff",
            "event": "at_slot",
            "to": "formation",
        },
    ]
    for k in range(50):
        t = T + 1 + 0.1 * k
        hold = "stale" if 20 <= k < 25 else None
        recs.append(
            {
                "v": 1,
                "t_s": t,
                "type": "tick",
                "lifecycle": "mission",
                "est": {"pos_map_m": [0.1 * k, 1.0, 1.2], "vel_map_m_s": [1, 0, 0], "yaw_rad": 0.0},
                "desired": {
                    "pos_map_m": [0.1 * k, 1.05, 1.2],
                    "vel_map_m_s": [1, 0, 0],
                    "acc_map_m_s2": [0, 0, 0],
                    "yaw_rad": 0.0,
                },
                "cmd": None,
                "leader": {"pos_map_m": [0.1 * k + 0.5, 1.0, 1.2], "heading_rad": 0.0, "v_h_m_s": 1.0},
                "traj": None,
                "hold": hold,
                "safety": {"active": False},
                "formation_error_m": 0.05,
                "future_field": 1,
            }
        )
    recs.append({"v": 2, "t_s": T + 9, "type": "tick"})  # a newer schema: skipped
    recs.append({"v": 1, "t_s": T + 9, "type": "some_new_type", "x": 1})  # unknown type: ignored
    lines = [json.dumps(r) for r in recs] + ['{"v": 1, "t_s": 1.8e9, "type": "ti']  # cut last line
    path.write_text("\n".join(lines) + "\n")


def test_the_reader_keeps_the_last_run_skips_other_versions_and_counts_broken_lines(tmp_path):
    p = tmp_path / "flight-2.jsonl"
    _write_log(p)
    log = read_flight_log(p)
    assert log.bad_lines == 1 and log.newer == 1
    run = log.last_run()
    assert run.node_id == "2" and run.vehicle_id == 2
    ts = tick_series(run)
    assert ts.t_s.shape == (50,) and ts.desired_pos_map_m[3, 1] == pytest.approx(1.05)
    assert ts.hold.count("stale") == 5


def test_replay_prints_a_summary_and_draws_the_plot(tmp_path, capsys):
    _write_log(tmp_path / "flight-2.jsonl")
    out = tmp_path / "plots"
    assert main(["replay", str(tmp_path), "--plot", str(out), "--json"]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text[: text.rindex("}") + 1])
    (node,) = summary["nodes"]
    assert node["states"] == ["ready", "takeoff", "formation"]
    assert node["holds"] == 1 and node["ticks"] == 50 and node["bad_lines"] == 1
    assert node["formation_error_m"] == {"mean": 0.05, "max": 0.05}
    assert (out / "replay.png").stat().st_size > 10_000


def test_replay_of_a_missing_log_is_a_one_line_error(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.jsonl")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_service_install_writes_the_unit_with_this_installation_and_validates_the_config(tmp_path, capsys):
    units, etc = tmp_path / "units", tmp_path / "etc"
    rc = main(
        [
            "service",
            "install",
            "--unit-dir",
            str(units),
            "--config-dir",
            str(etc),
            "--no-reload",
            "--config",
            "config/daemon/sitl-vehicle-1.yaml",
            "--name",
            "v1",
            "--exec",
            "/opt/sp/bin/swarmpilotd",
        ]
    )
    assert rc == 0
    unit = (units / "swarmpilotd@.service").read_text()
    assert f"ExecStart=/opt/sp/bin/swarmpilotd --config {etc}/%i.yaml" in unit
    assert "Type=notify" in unit and "WatchdogSec=" in unit
    assert (etc / "v1.yaml").read_text() == open("config/daemon/sitl-vehicle-1.yaml").read()


def test_service_install_dry_run_changes_nothing_and_a_bad_config_installs_nothing(tmp_path, capsys):
    units = tmp_path / "units"
    assert main(["service", "install", "--unit-dir", str(units), "--dry-run", "--enable", "v1"]) == 0
    out = capsys.readouterr().out
    assert "would run: systemctl daemon-reload" in out and "systemctl enable --now swarmpilotd@v1" in out
    assert not units.exists()
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nid: 1\nmavlink: {url: 'udpin:127.0.0.1:14540'}\n")
    assert main(["service", "install", "--unit-dir", str(units), "--no-reload", "--config", str(bad)]) == 2
    assert not units.exists()
