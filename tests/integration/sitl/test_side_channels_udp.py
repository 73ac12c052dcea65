"""Over real sockets: perception datagrams reach only the sensing vehicle's port, the ground-truth file
never carries them, and instances sit on PX4's ports (instances 5 and 6: 14545/14585, 14546/14586)."""

from __future__ import annotations

import json
import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl import PERCEPTION_PORT_BASE, Simulator, SimWorld, SpawnPose  # noqa: E402
from swarmpilot.config import load_world  # noqa: E402

WORLD = """
version: 1
bounds: {min_m: [0, 0, 0], max_m: [20, 10, 3]}
obstacles:
  - {id: late, box: {min_m: [2.0, 4.0, 0], max_m: [2.2, 6.0, 3]}, hidden: true}
"""


def _listen(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.2)
    return s


def test_perception_goes_to_the_sensing_vehicle_only_and_instances_use_px4_ports(tmp_path) -> None:
    wpath = tmp_path / "w.yaml"
    wpath.write_text(WORLD)
    gt_path = tmp_path / "gt.jsonl"
    near, far = _listen(PERCEPTION_PORT_BASE + 5), _listen(PERCEPTION_PORT_BASE + 6)
    mav = mavutil.mavlink_connection("udpin:127.0.0.1:14546", source_system=255, source_component=190)
    try:
        sim = Simulator(world=SimWorld(load_world(str(wpath))), first_instance=5, gcs_link=False,
                        vehicles=[SpawnPose((1.0, 5.0, 0.0)), SpawnPose((12.0, 5.0, 0.0))],
                        ground_truth_path=str(gt_path))
        with sim:
            got = None
            deadline = time.monotonic() + 30.0
            while got is None and time.monotonic() < deadline:
                try:
                    got = json.loads(near.recv(65535))
                except TimeoutError:
                    pass
            hb = mav.wait_heartbeat(timeout=30.0)
            sim.wait(0.5, timeout_s=30.0)
            with pytest.raises(TimeoutError):
                far.recv(65535)
        assert got is not None, "no perception datagram within 30 s"
        assert (got["schema"], got["type"], got["instance"], got["id"]) == (1, "obstacle", 5, "late")
        assert len(got["vertices_m"]) == 8
        assert hb is not None and mav.target_system == 7  # instance 6 = system id 7 on 14546
        text = gt_path.read_text()
        assert text.count("\n") >= 5 and "late" not in text and "vertices_m" not in text
    finally:
        near.close()
        far.close()
        mav.close()
