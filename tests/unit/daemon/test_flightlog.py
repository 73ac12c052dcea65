"""Flight log records: one JSON object per line, schema version and time on each, NaN as null."""

import math

import numpy as np

from swarmpilot.daemon.flightlog import FlightLog, read_flight_log


def test_records_are_json_lines_with_version_time_and_type_and_non_finite_numbers_become_null(tmp_path):
    log = FlightLog(tmp_path / "logs", "7", clock=lambda: 12.5).open()
    log.write("tick", est={"pos_map_m": np.array([1.0, 2.0, math.nan])}, hold=None)
    log.write("plan", t_s=3.0, solve_ms=math.inf, kind="not the record type")
    log.close()
    path = tmp_path / "logs" / "flight-7.jsonl"
    with open(path, "a") as f:
        f.write('{"v": 1, "t_s": 1')  # a torn last line (power loss) is skipped by readers
    recs = read_flight_log(path)
    assert recs == [
        {"v": 1, "t_s": 12.5, "type": "tick", "est": {"pos_map_m": [1.0, 2.0, None]}, "hold": None},
        {"v": 1, "t_s": 3.0, "type": "plan", "solve_ms": None, "kind": "not the record type"},
    ]
    assert log.records == 2 and log.errors == 0


def test_without_a_directory_nothing_is_written():
    log = FlightLog(None, "7").open()
    log.write("tick", x=1)
    assert log.path is None and log.records == 0
