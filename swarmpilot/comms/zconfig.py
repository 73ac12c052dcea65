"""Zenoh configuration: load one of config/zenoh/*.json5 and apply overrides (key path -> value).

Shipped files: peer.json5 (default, one Wi-Fi), router-client.json5 + zenohd.json5 (router set-up),
tls.json5 (TLS, mTLS and access control). Overrides use Zenoh's config paths, e.g.
{"listen/endpoints": ["tcp/127.0.0.1:17447"], "scouting/multicast/enabled": False}.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from swarmpilot.errors import ConfigError

# Used when no file is given and the shipped one is not found (an installed wheel has no config/).
DEFAULT_PEER: dict[str, Any] = {
    "mode": "peer",
    "listen/endpoints": ["tcp/0.0.0.0:0"],
    "scouting/multicast/enabled": True,
    "scouting/gossip/enabled": True,
    "transport/link/tx/lease": 1000,
    "transport/link/tx/keep_alive": 4,
}

SHIPPED_DIR = Path(__file__).resolve().parents[2] / "config" / "zenoh"
SHIPPED = {name: SHIPPED_DIR / f"{name}.json5" for name in ("peer", "router-client", "zenohd", "tls")}


def load_zenoh_config(path: str | os.PathLike[str] | None = None,
                      overrides: Mapping[str, Any] | None = None) -> Any:
    """A zenoh.Config from `path` (a file or a shipped name: peer, router-client, zenohd, tls)."""
    import zenoh  # imported here: nothing happens at import time of swarmpilot.comms

    if path is None:
        path = SHIPPED["peer"] if SHIPPED["peer"].is_file() else None
    elif str(path) in SHIPPED:
        path = SHIPPED[str(path)]
    if path is None:
        conf = zenoh.Config()
        _apply(conf, DEFAULT_PEER, "built-in peer config")
    else:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"{p}: zenoh config file not found")
        try:
            conf = zenoh.Config.from_file(str(p))
        except Exception as exc:  # zenoh.ZError with a long Rust message: keep its first line
            raise ConfigError(f"{p}: invalid zenoh config: {_first_line(exc)}") from None
    _apply(conf, overrides or {}, str(path or "zenoh config"))
    return conf


def _apply(conf: Any, overrides: Mapping[str, Any], name: str) -> None:
    for key, value in overrides.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise ConfigError(f"{name}: override {key}: {_first_line(exc)}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    cut = text.find(" at /")  # drop the Rust source location
    return text[:cut] if cut > 0 else text


def loopback_overrides(listen_port: int, connect_ports: Sequence[int] = (),
                       lease_ms: int = 1000) -> dict[str, Any]:
    """Tests and `sim run`: fixed 127.0.0.1 tcp endpoints, no multicast scouting, short lease."""
    return {
        "mode": "peer",
        "listen/endpoints": [f"tcp/127.0.0.1:{listen_port}"],
        "connect/endpoints": [f"tcp/127.0.0.1:{p}" for p in connect_ports],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
        "transport/link/tx/lease": lease_ms,
        "transport/link/tx/keep_alive": 4,
    }


# Tests and benchmarks of comms/gcs take their Zenoh ports from 17400-17499 (17500-17599 belongs to
# the daemon's tests; 17540+i is also the simulator's perception UDP port).
TEST_PORTS = (17400, 17500)


def free_tcp_ports(n: int, start: int = TEST_PORTS[0], stop: int = TEST_PORTS[1]) -> list[int]:
    """n loopback TCP ports that are free now, searched upward from `start` (racy, but rarely)."""
    ports: list[int] = []
    port = start + (os.getpid() * 7) % (stop - start)  # spread parallel test runs apart
    tried = 0
    while len(ports) < n and tried < stop - start:
        tried += 1
        port = start + (port - start + 1) % (stop - start)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        ports.append(port)
    if len(ports) < n:
        raise ConfigError(f"no {n} free TCP ports in [{start}, {stop})")
    return ports
