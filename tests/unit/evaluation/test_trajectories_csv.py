"""trajectories.csv: the DESIGN 8 header, round trip, and one-line errors on bad files."""

import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.evaluation.trajectories import (
    HEADER,
    Trajectories,
    read_trajectories_csv,
    write_trajectories_csv,
)


def _table(n=5):
    t = np.arange(n) * 0.1
    pos = np.zeros((n, 3, 3))
    pos[:, :, 0] = t[:, None] + np.array([0.0, -0.5, -0.9])
    pos[:, :, 2] = 1.2
    yaw = np.full((n, 3), 0.25)
    return Trajectories(t, (0, 1, 2), pos, yaw)


def test_written_csv_has_the_contract_header_and_one_row_per_vehicle_per_sample(tmp_path):
    path = tmp_path / "trajectories.csv"
    write_trajectories_csv(path, _table(5))
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(HEADER) == "t_s,vehicle_id,x_m,y_m,z_m,yaw_rad"
    assert len(lines) == 1 + 5 * 3
    assert lines[1].split(",")[:2] == ["0.000", "0"]


def test_csv_round_trip_keeps_times_ids_and_poses(tmp_path):
    path = tmp_path / "t.csv"
    tab = _table(7)
    write_trajectories_csv(path, tab)
    back = read_trajectories_csv(path)
    assert back.vehicle_ids == (0, 1, 2)
    np.testing.assert_allclose(back.t_s, tab.t_s, atol=1e-3)
    np.testing.assert_allclose(back.pos_map_m, tab.pos_map_m, atol=1e-4)
    np.testing.assert_allclose(back.yaw_rad, tab.yaw_rad, atol=1e-5)
    assert back.sample_rate_hz() == pytest.approx(10.0, rel=1e-3)


@pytest.mark.parametrize(
    "text, message",
    [
        ("t,vehicle_id,x_m,y_m,z_m,yaw_rad\n0,0,0,0,0,0\n", "header"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n0,0,0,0,0\n", "columns"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n0,0,a,0,0,0\n", "not a number"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n0,0,0,0,0,0\n0,1,0,0,0,0\n0.1,0,0,0,0,0\n", "lacks"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n0.1,0,0,0,0,0\n0.0,0,0,0,0,0\n", "increase"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n0,0,0,0,0,0\n0,0,0,0,0,0\n", "twice"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n0,0,nan,0,0,0\n", "finite"),
        ("t_s,vehicle_id,x_m,y_m,z_m,yaw_rad\n", "no samples"),
    ],
)
def test_reading_a_bad_csv_raises_a_one_line_input_error(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as exc:
        read_trajectories_csv(path)
    assert "\n" not in str(exc.value)


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_trajectories_csv(tmp_path / "nope.csv")


def test_table_rejects_mismatched_shapes_and_unsorted_times():
    with pytest.raises(InputError, match="shape"):
        Trajectories(np.arange(3.0), (0, 1), np.zeros((3, 3, 3)), np.zeros((3, 2)))
    with pytest.raises(InputError, match="increasing"):
        Trajectories(np.array([0.0, 0.2, 0.1]), (0,), np.zeros((3, 1, 3)), np.zeros((3, 1)))
