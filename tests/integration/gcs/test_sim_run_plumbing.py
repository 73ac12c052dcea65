"""`sim run` orchestration with the real simulator and stand-in daemons: processes, start sequence, the
flight limit, clean shutdown, and the run directory built from the ground truth."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from swarmpilot.comms.zconfig import free_tcp_ports
from swarmpilot.gcs.cli import main

STUB = Path(__file__).with_name("stub_daemon.py")


def test_sim_run_starts_every_process_stops_them_cleanly_and_writes_the_run_directory(tmp_path, capsys):
    port = free_tcp_ports(1)[0]
    out = tmp_path / "run"
    rc = main(
        [
            "sim",
            "run",
            "config/missions/corridor.yaml",
            "--out",
            str(out),
            "--first-instance",
            "30",
            "--zenoh-port",
            str(min(port, 17490)),
            "--swarm",
            "plumb",
            "--max-time",
            "4",
            "--candidates",
            "gcs,1",
            "--daemon-cmd",
            f"{sys.executable} {STUB}",
            "--no-plots",
            "--quiet",
        ]
    )
    text = capsys.readouterr()
    assert rc == 1, text.err  # stand-ins never fly to the target: the limit lands them
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "timeout" and summary["reached_target"] is False
    assert summary["runner"] == "sim run" and summary["leader_changes"] >= 1
    notes = json.loads((out / "events.json").read_text())["notes"]
    assert set(notes["exit_codes"]) == {
        "sitl",
        "planner-gcs",
        "planner-v1",
        "vehicle-1",
        "vehicle-2",
        "vehicle-3",
        "vehicle-4",
    }
    assert all(code == 0 for code in notes["exit_codes"].values()), notes["exit_codes"]
    for name in notes["exit_codes"]:
        assert (out / "logs" / f"{name}.log").exists()
    # Generated daemon configs are valid for the real daemon's loader, on the DESIGN 8 ports (i >= 10).
    from swarmpilot.daemon.config import load_daemon_config

    v3 = load_daemon_config(out / "config" / "vehicle-3.yaml")
    assert v3.mavlink.url == "udpin:127.0.0.1:15572" and v3.perception.port == 17572
    assert v3.planner.candidate is False
    # the mission has a global fix: the daemons fly the autopilot estimate minus its observed drift, and
    # feed forward the simulated vehicle's drag (sih-quadx: 1 N/(m/s) / 1 kg)
    assert v3.estimation.source == "autopilot_fix" and v3.estimation.relative_localization
    assert v3.follower.drag_ff_1_s == 1.0
    assert v3.estimation.lag_prior_s == 0.18  # sih-quadx est_lag_s: the drift filter starts from it
    # Vehicle candidate 1 is a planner-only node v1 beside vehicle 1's daemon (its own process).
    assert load_daemon_config(out / "config" / "vehicle-1.yaml").planner.candidate is False
    v1p = load_daemon_config(out / "config" / "planner-v1.yaml")
    assert v1p.planner.candidate is True and not v1p.is_vehicle and v1p.node_id == "v1"
    # trajectories.csv: header, vehicles 0..4 at the same times, >= 10 Hz, ground truth on the ground.
    rows = list(csv.DictReader((out / "trajectories.csv").open()))
    assert list(rows[0]) == ["t_s", "vehicle_id", "x_m", "y_m", "z_m", "yaw_rad"]
    by_t: dict[str, set[str]] = {}
    for r in rows:
        by_t.setdefault(r["t_s"], set()).add(r["vehicle_id"])
    assert all(ids == {"0", "1", "2", "3", "4"} for ids in by_t.values())
    ts = sorted(float(t) for t in by_t)
    assert len(ts) > 20 and max(b - a for a, b in zip(ts, ts[1:], strict=False)) <= 0.1 + 1e-6
    assert ts[0] == 0.0
    z = [float(r["z_m"]) for r in rows if r["vehicle_id"] != "0"]
    assert max(z) < 0.05  # the stand-ins never armed the simulated vehicles
    assert (out / "ground_truth.jsonl").stat().st_size > 0 and (out / "bus.jsonl").stat().st_size > 0


def test_a_zenoh_port_in_use_aborts_sim_run_with_one_line_and_no_traceback(tmp_path, capsys):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rc = main(["sim", "run", "config/missions/corridor.yaml", "--out", str(tmp_path / "run"),
                   "--first-instance", "70", "--zenoh-port", str(port), "--no-plots", "--quiet"])
    err = capsys.readouterr()
    assert rc == 2
    assert "the ground station's Zenoh session did not open (" in err.out + err.err
    assert "Address already in use" in err.out + err.err and "Traceback" not in err.out + err.err
