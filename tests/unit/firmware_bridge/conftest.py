"""A small scripted MAVLink autopilot peer on loopback UDP, for testing the bridge's protocol logic."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

PX4_HOLD = (3 << 24) | (4 << 16)


class ScriptedAutopilot:
    """Answers like an autopilot from a script: per command, a queue of reply lists.
    A reply list of MAV_RESULTs is sent as that many COMMAND_ACKs ([0, 1] is PX4's double ACK);
    "drop" sends nothing. Commands without a script are ACCEPTED."""

    def __init__(
        self,
        autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
        sysid: int = 1,
        custom_mode: int = PX4_HOLD,
        signing_key: bytes | None = None,
        heartbeat_hz: float = 20.0,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.autopilot = autopilot
        self.custom_mode = custom_mode
        self.armed = False
        self.script: dict[int, list] = {}
        self.commands: list = []  # COMMAND_LONG received
        self.setpoints: list[tuple[float, object]] = []
        self.params: dict[str, tuple[float, int]] = {}
        self.param_names: set[str] | None = None  # None: answer every PARAM_REQUEST_READ
        self.heartbeats_from_bridge: list = []
        self.bad = 0
        self.unsigned_rejected = 0
        self.statustext_on_deny = ""
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._hb_period = 1.0 / heartbeat_hz
        self._threads = [
            threading.Thread(target=self._rx, daemon=True),
            threading.Thread(target=self._hb, daemon=True),
        ]

    # file-like for pymavlink
    def write(self, buf: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(buf, self.peer)

    def start(self) -> ScriptedAutopilot:
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.sock.close()

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)

    def _hb(self) -> None:
        while not self._stop.is_set():
            if self.peer is not None:
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                )
                with self.lock:
                    self.mav.heartbeat_send(
                        mavlink.MAV_TYPE_QUADROTOR,
                        self.autopilot,
                        base,
                        self.custom_mode,
                        mavlink.MAV_STATE_STANDBY,
                    )
                    self.mav.local_position_ned_send(0, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)
            self._stop.wait(self._hb_period)

    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            self.peer = addr
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink.MAVError:
                self.bad += 1
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.bad += 1
                    if "signature" in str(m.reason).lower():
                        self.unsigned_rejected += 1
                    continue
                with self.lock:
                    self._handle(m)

    def _ack(self, command: int, result: int) -> None:
        self.mav.command_ack_send(command, result)

    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            self.heartbeats_from_bridge.append(m)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append((time.monotonic(), m))
        elif kind == "PARAM_SET":
            name = m.param_id.rstrip("\x00")
            self.params[name] = (m.param_value, m.param_type)
            self.mav.param_value_send(name.encode(), m.param_value, m.param_type, 1, 0)
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id.rstrip("\x00")
            if self.param_names is not None and name not in self.param_names:
                return  # an unknown parameter gets no answer
            value, ptype = self.params.get(name, (0.0, mavlink.MAV_PARAM_TYPE_INT32))
            self.mav.param_value_send(name.encode(), value, ptype, 1, 0)
        elif kind == "COMMAND_LONG":
            self.commands.append(m)
            queue = self.script.get(m.command)
            replies = queue.pop(0) if queue else [0]
            if replies == "drop":
                return
            if replies and replies[-1] != 0 and self.statustext_on_deny:
                self.mav.statustext_send(mavlink.MAV_SEVERITY_CRITICAL, self.statustext_on_deny.encode())
            for r in replies:
                self._ack(m.command, r)
            if replies and replies[-1] == 0:
                self._apply(m)

    def _apply(self, m) -> None:
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 == 1
        elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
            if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
                self.custom_mode = (int(m.param3) << 24) | (int(m.param2) << 16)
            else:
                self.custom_mode = int(m.param2)
            self.mav.current_mode_send(0, self.custom_mode, self.custom_mode)
        elif m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == 148:
            self.mav.autopilot_version_send(
                0, (1 << 24) | (16 << 16) | (0 << 8) | 255, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
            )


@pytest.fixture
def peer_factory():
    made: list[ScriptedAutopilot] = []

    def make(**kw) -> ScriptedAutopilot:
        p = ScriptedAutopilot(**kw).start()
        made.append(p)
        return p

    yield make
    for p in made:
        p.stop()


@pytest.fixture
def bridge_factory():
    from firmware_bridge import Bridge, BridgeConfig

    made = []

    def make(peer: ScriptedAutopilot, **kw):
        kw.setdefault("command_timeout_s", 1.5)
        kw.setdefault("command_retry_s", 0.3)
        kw.setdefault("mode_timeout_s", 1.5)
        kw.setdefault("heartbeat_hz", 10.0)
        kw.setdefault("heartbeat_timeout_s", 3.0)
        kw.setdefault("rates_hz", ())
        cfg = BridgeConfig(url=f"udpout:127.0.0.1:{peer.port}", **kw)
        b = Bridge(cfg)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


class FakeClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


@pytest.fixture
def fake_clock():
    return FakeClock()
