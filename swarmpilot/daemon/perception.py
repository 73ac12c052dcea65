"""Sensed obstacles: the simulator's perception datagrams (docs/sitl.md) -> comms Obstacle messages."""

from __future__ import annotations

import json
import logging
import socket
import threading
from collections.abc import Callable
from typing import Any

from swarmpilot.comms.messages import Obstacle
from swarmpilot.errors import InputError

log = logging.getLogger(__name__)
MAX_DATAGRAM = 65000


def obstacle_from_datagram(data: bytes, origin: str, t_s: float) -> Obstacle:
    """{"schema": 1, "type": "obstacle", "id", "vertices_m": [[x, y, z], ...]} -> Obstacle (source sensed).
    Raises InputError (one line) for anything else."""
    try:
        msg = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise InputError("perception datagram: not JSON") from None
    if not isinstance(msg, dict) or msg.get("schema") != 1 or msg.get("type") != "obstacle":
        raise InputError("perception datagram: not a schema-1 obstacle")
    oid, verts = msg.get("id"), msg.get("vertices_m")
    if not isinstance(oid, str) or not isinstance(verts, list):
        raise InputError("perception datagram: id or vertices_m missing")
    try:
        vs = tuple((float(v[0]), float(v[1]), float(v[2])) for v in verts if len(v) == 3)
    except (TypeError, ValueError):
        raise InputError("perception datagram: vertices_m must be [x, y, z] numbers") from None
    if len(vs) != len(verts):
        raise InputError("perception datagram: vertices_m must be [x, y, z] triples")
    return Obstacle(id=oid, source="sensed", origin=origin, t_s=t_s, vertices_m=vs)


class UdpPerception:
    """Listens on 127.0.0.1:port; every valid obstacle goes to on_obstacle, every bad datagram is counted."""

    def __init__(self, port: int, origin: str, on_obstacle: Callable[[Obstacle], None],
                 clock: Callable[[], float], host: str = "127.0.0.1") -> None:
        self.port, self.host = port, host
        self.origin = origin
        self._on = on_obstacle
        self._clock = clock
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.received = 0
        self.bad = 0
        self.seen: set[str] = set()

    def open(self) -> UdpPerception:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((self.host, self.port))
        s.settimeout(0.2)
        self._sock = s
        self._thread = threading.Thread(target=self._run, name="perception", daemon=True)
        self._thread.start()
        return self

    def handle(self, data: bytes) -> Obstacle | None:
        try:
            ob = obstacle_from_datagram(data, self.origin, self._clock())
        except InputError as exc:
            self.bad += 1
            log.warning("%s (dropped, %d so far)", exc, self.bad)
            return None
        self.received += 1
        self.seen.add(ob.id)
        try:
            self._on(ob)
        except Exception:  # publishing failed: counted, the listener goes on
            self.bad += 1
            log.exception("publishing sensed obstacle %s failed", ob.id)
        return ob

    def _run(self) -> None:
        sock: Any = self._sock
        while not self._stop.is_set():
            try:
                data, _ = sock.recvfrom(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                break
            self.handle(data)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
