"""Fixtures for Zenoh integration tests: free loopback ports, a hub session, child node processes."""

from __future__ import annotations

import importlib.util
import uuid
from pathlib import Path

import pytest

from swarmpilot.comms.session import CommsConfig, SwarmSession
from swarmpilot.comms.zconfig import free_tcp_ports, loopback_overrides

_spec = importlib.util.spec_from_file_location("comms_harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)


@pytest.fixture
def swarm():
    """(hub session factory, Swarm of children). The hub is this test process's own session."""
    ports = free_tcp_ports(12)
    name = "it" + uuid.uuid4().hex[:8]  # a fresh swarm name: no cross-talk between tests
    sw = harness.Swarm(ports, name)
    sessions = []

    def hub(node_id: str = "gcs", roster=None) -> SwarmSession:
        s = SwarmSession(CommsConfig(swarm=name, zenoh_overrides=loopback_overrides(ports[0]),
                                     roster=roster), node_id)
        sessions.append(s.open())
        return s

    try:
        yield hub, sw
    finally:
        sw.stop_all()
        for s in sessions:
            s.close()
