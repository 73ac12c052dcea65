"""Fixtures for the ground-station tests: stub daemons and planner candidates in child processes."""

from __future__ import annotations

import importlib.util
import uuid
from pathlib import Path

import pytest

from swarmpilot.comms.session import CommsConfig, SwarmSession
from swarmpilot.comms.zconfig import free_tcp_ports, loopback_overrides

_HARNESS = Path(__file__).resolve().parents[1] / "comms" / "harness.py"
_spec = importlib.util.spec_from_file_location("comms_harness_gcs", _HARNESS)
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


class Bus:
    """The children (harness.Swarm), a hub session in this process, and CLI arguments to join them."""

    def __init__(self) -> None:
        self.ports = free_tcp_ports(12)
        self.name = "gcs" + uuid.uuid4().hex[:8]
        self.swarm = harness.Swarm(self.ports, self.name)
        self.hub = SwarmSession(
            CommsConfig(swarm=self.name, zenoh_overrides=loopback_overrides(self.ports[0])), "hub"
        ).open()

    def cli_args(self) -> list[str]:
        out = ["--swarm", self.name]
        for p in [self.ports[0]] + [pr.args["listen"] for pr in self.swarm.procs if pr.popen.poll() is None]:
            out += ["--connect", f"tcp/127.0.0.1:{p}"]
        return out

    def close(self) -> None:
        self.swarm.stop_all()
        self.hub.close()


@pytest.fixture
def bus():
    b = Bus()
    try:
        yield b
    finally:
        b.close()
