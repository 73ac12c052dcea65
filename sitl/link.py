"""MAVLink 2 endpoints of a simulated vehicle: UDP sockets on PX4's ports, or an in-memory loopback."""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as mavlink  # noqa: E402  (superset of common, has CURRENT_MODE)

HOST = "127.0.0.1"
GCS_PORT = 14550


@dataclass(frozen=True)
class PortPlan:
    """UDP ports of instance i (system id i+1), DESIGN section 8."""

    companion_listen: int
    companion_send: int
    gcs_listen: int
    gcs_send: int


def ports_for_instance(i: int) -> PortPlan:
    """PX4 multi-vehicle ports; from i = 10 on 15540+i / 15580+i (PX4 would share 14549)."""
    if i < 0:
        raise ValueError(f"instance must be >= 0, got {i}")
    if i < 10:
        return PortPlan(14580 + i, 14540 + i, 18570 + i, GCS_PORT)
    return PortPlan(15580 + i, 15540 + i, 18570 + i, GCS_PORT)


class Link:
    """One MAVLink channel of a vehicle. Subclasses implement _transmit(bytes)."""

    def __init__(self, name: str, sysid: int, compid: int = 1) -> None:
        self.name = name
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx.robust_parsing = True
        self.sent = 0
        self.sent_by_id: dict[int, int] = {}
        self.received = 0
        self.dropped = 0  # malformed or unparseable input

    def send(self, msg: mavlink.MAVLink_message) -> None:
        try:
            buf = msg.pack(self.mav)
        except Exception:  # a bad field value is our bug; count it, never crash the loop
            self.dropped += 1
            return
        self.sent += 1
        mid = msg.get_msgId()
        self.sent_by_id[mid] = self.sent_by_id.get(mid, 0) + 1
        self._transmit(buf)

    def parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        try:
            msgs = self.rx.parse_buffer(data) or []
        except Exception:
            self.dropped += 1
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.dropped += 1
            else:
                out.append(m)
        self.received += len(out)
        return out

    def _transmit(self, buf: bytes) -> None:
        raise NotImplementedError

    def fileno(self) -> int:
        return -1

    def poll(self) -> list[mavlink.MAVLink_message]:
        return []

    def flush(self) -> None:
        """Send what _transmit collected (UDP batches packets into datagrams)."""

    def close(self) -> None:
        pass


class UdpLink(Link):
    """Listens on 127.0.0.1:listen_port, sends to 127.0.0.1:send_port (and replies to any sender)."""

    MAX_DATAGRAM = 1400

    def __init__(self, name: str, sysid: int, listen_port: int, send_port: int) -> None:
        super().__init__(name, sysid)
        self.listen_port = listen_port
        self.send_addr = (HOST, send_port)
        self.sock: socket.socket | None = None
        self.peers: set[tuple[str, int]] = set()
        self._out = bytearray()

    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((HOST, self.listen_port))
        except OSError as exc:
            s.close()
            raise OSError(f"{self.name}: cannot bind UDP {HOST}:{self.listen_port} ({exc.strerror})") from None
        s.setblocking(False)
        self.sock = s

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock else -1

    def _transmit(self, buf: bytes) -> None:
        # Like PX4's mavlink module on UDP: packets are collected and sent as one datagram per cycle
        # (flush(), called by the simulator every few milliseconds), at most MAX_DATAGRAM bytes.
        if self.sock is None:
            return
        if len(self._out) + len(buf) > self.MAX_DATAGRAM:
            self.flush()
        self._out += buf

    def flush(self) -> None:
        if not self._out or self.sock is None:
            return
        data = bytes(self._out)
        self._out.clear()
        try:
            self.sock.sendto(data, self.send_addr)
        except OSError:
            pass  # nobody listening yet: PX4 keeps sending too
        for p in self.peers:
            if p != self.send_addr:
                try:
                    self.sock.sendto(data, p)
                except OSError:
                    pass

    def poll(self) -> list[mavlink.MAVLink_message]:
        if self.sock is None:
            return []
        out: list[mavlink.MAVLink_message] = []
        for _ in range(256):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if addr != self.send_addr and len(self.peers) < 8:
                self.peers.add(addr)
            out.extend(self.parse(data))
        return out

    def close(self) -> None:
        if self.sock is not None:
            self.flush()
            self.sock.close()
            self.sock = None


class LoopbackLink(Link):
    """In-memory link for deterministic tests: outgoing messages are decoded into `outbox`."""

    def __init__(self, name: str, sysid: int, on_message: Callable[[mavlink.MAVLink_message], None] | None = None):
        super().__init__(name, sysid)
        self.outbox: list[mavlink.MAVLink_message] = []
        self.inbox: list[bytes] = []
        self._dec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self._enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.on_message = on_message

    def _transmit(self, buf: bytes) -> None:
        for m in self._dec.parse_buffer(buf) or []:
            self.outbox.append(m)
            if self.on_message is not None:
                self.on_message(m)

    def inject(self, msg: mavlink.MAVLink_message) -> None:
        """Queue a message as if a client had sent it (picked up at the next poll)."""
        self.inbox.append(msg.pack(self._enc))

    def poll(self) -> list[mavlink.MAVLink_message]:
        out: list[mavlink.MAVLink_message] = []
        data, self.inbox = self.inbox, []
        for d in data:
            out.extend(self.parse(d))
        return out

    def encoder(self) -> mavlink.MAVLink:
        return self._enc
