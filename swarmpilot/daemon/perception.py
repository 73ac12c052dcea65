"""The simulator's perception datagrams (docs/sitl.md): sensed obstacles -> comms Obstacle messages, the
mission's global fixes and the cameras' pattern detections -> the daemon's estimator."""

from __future__ import annotations

import json
import logging
import math
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarmpilot.comms.messages import Obstacle
from swarmpilot.errors import InputError

log = logging.getLogger(__name__)
MAX_DATAGRAM = 65000


@dataclass(frozen=True)
class GlobalFixReading:
    """One absolute position fix: map frame, m; 1-sigma, m; received at t_s (daemon clock)."""

    pos_map_m: tuple[float, float, float]
    sigma_m: float
    t_s: float


@dataclass(frozen=True)
class CameraMeasurement:
    """One pattern seen by one camera: pixel centre, position and covariance in that camera's frame."""

    camera: str
    u_px: float
    v_px: float
    pos_cam_m: tuple[float, float, float]
    cov_cam_m2: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class DetectionsReading:
    """One frame of the camera ring (all its cameras), received at t_s (daemon clock)."""

    measurements: tuple[CameraMeasurement, ...]
    t_s: float


MAX_DETECTIONS = 64  # per datagram: more is clutter or a broken camera process


def _decode(data: bytes) -> dict:
    try:
        msg = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise InputError("perception datagram: not JSON") from None
    if not isinstance(msg, dict) or msg.get("schema") != 1:
        raise InputError("perception datagram: not schema 1")
    return msg


def parse_datagram(data: bytes, origin: str, t_s: float) -> Obstacle | GlobalFixReading | DetectionsReading:
    """An obstacle, a global fix or a camera frame; raises InputError (one line) for anything else."""
    msg = _decode(data)
    if msg.get("type") == "global_fix":
        return _global_fix(msg, t_s)
    if msg.get("type") == "pattern_detections":
        return _detections(msg, t_s)
    return _obstacle(msg, origin, t_s)


def _detections(msg: dict, t_s: float) -> DetectionsReading:
    bad = "perception datagram: pattern_detections needs cameras [{camera, detections: [{u_px, v_px, " \
          "position_cam_m [3], cov_cam_m2 [3x3]}]}]"
    cams = msg.get("cameras")
    if not isinstance(cams, list):
        raise InputError(bad)
    out: list[CameraMeasurement] = []
    try:
        for c in cams:
            name = c["camera"]
            if not isinstance(name, str) or not isinstance(c["detections"], list):
                raise InputError(bad)
            for d in c["detections"]:
                pos = tuple(float(v) for v in d["position_cam_m"])
                cov = tuple(tuple(float(v) for v in row) for row in d["cov_cam_m2"])
                u, v = float(d["u_px"]), float(d["v_px"])
                vals = (*pos, *(x for row in cov for x in row), u, v)
                if len(pos) != 3 or len(cov) != 3 or any(len(r) != 3 for r in cov) \
                        or not all(math.isfinite(x) for x in vals):
                    raise InputError(bad)
                if not 1e-3 < math.dist(pos, (0.0, 0.0, 0.0)) < 100.0:
                    raise InputError("perception datagram: pattern_detections position_cam_m must be "
                                     "0.001-100 m from the camera")
                out.append(CameraMeasurement(name, u, v, pos, cov))  # type: ignore[arg-type]
    except (KeyError, TypeError, ValueError):
        raise InputError(bad) from None
    if len(out) > MAX_DETECTIONS:
        raise InputError(f"perception datagram: more than {MAX_DETECTIONS} pattern detections")
    return DetectionsReading(tuple(out), t_s)


def _global_fix(msg: dict, t_s: float) -> GlobalFixReading:
    pos, sigma = msg.get("pos_map_m"), msg.get("sigma_m")
    try:
        p = tuple(float(v) for v in pos)  # type: ignore[union-attr]
        sg = float(sigma)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError("perception datagram: global_fix needs pos_map_m [x, y, z] and sigma_m") from None
    if len(p) != 3 or not all(math.isfinite(v) for v in p) or not (math.isfinite(sg) and sg > 0):
        raise InputError("perception datagram: global_fix needs a finite pos_map_m [x, y, z] and sigma_m > 0")
    return GlobalFixReading((p[0], p[1], p[2]), sg, t_s)


def obstacle_from_datagram(data: bytes, origin: str, t_s: float) -> Obstacle:
    """{"schema": 1, "type": "obstacle", "id", "vertices_m": [[x, y, z], ...]} -> Obstacle (source sensed).
    Raises InputError (one line) for anything else."""
    return _obstacle(_decode(data), origin, t_s)


def _obstacle(msg: dict, origin: str, t_s: float) -> Obstacle:
    if msg.get("type") != "obstacle":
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
    """Listens on 127.0.0.1:port; every valid obstacle goes to on_obstacle, every global fix to on_fix
    and every camera frame to on_detections (each dropped and counted as `*_unused` without a consumer),
    every bad datagram is counted."""

    def __init__(self, port: int, origin: str, on_obstacle: Callable[[Obstacle], None],
                 clock: Callable[[], float], host: str = "127.0.0.1",
                 on_fix: Callable[[GlobalFixReading], None] | None = None,
                 on_detections: Callable[[DetectionsReading], None] | None = None) -> None:
        self.port, self.host = port, host
        self.origin = origin
        self._on = on_obstacle
        self._on_fix = on_fix
        self.fixes = 0
        self.fixes_unused = 0
        self._on_detections = on_detections
        self.frames = 0
        self.frames_unused = 0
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

    def handle(self, data: bytes) -> Obstacle | GlobalFixReading | DetectionsReading | None:
        try:
            ob = parse_datagram(data, self.origin, self._clock())
        except InputError as exc:
            self.bad += 1
            log.warning("%s (dropped, %d so far)", exc, self.bad)
            return None
        if isinstance(ob, GlobalFixReading | DetectionsReading):
            fix = isinstance(ob, GlobalFixReading)
            consumer = self._on_fix if fix else self._on_detections
            if consumer is None:
                if fix:
                    self.fixes_unused += 1
                else:
                    self.frames_unused += 1
                return ob
            if fix:
                self.fixes += 1
            else:
                self.frames += 1
            try:
                consumer(ob)  # type: ignore[arg-type]
            except Exception:
                self.bad += 1
                log.exception("%s handling failed", "global fix" if fix else "pattern detections")
            return ob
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
