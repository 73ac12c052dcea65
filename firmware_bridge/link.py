"""The MAVLink 2 link: connection by URL, our HEARTBEAT, a receive thread that never dies on bad
traffic, link health, optional signing, and subscriptions for request/response waits."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from firmware_bridge import _mav
from firmware_bridge.errors import BridgeInputError, HeartbeatTimeout, NotConnected
from firmware_bridge.health import LinkHealth
from firmware_bridge.modes import Autopilot
from firmware_bridge.url import LinkUrl, parse_url

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_AUTOPILOT_INVALID = 8
_NOT_VEHICLES = {6, 18, 26, 27}  # GCS, onboard controller, gimbal, ADSB
PROVISIONAL_SYSTEM_ID = 245  # our id until the autopilot's is known (source_system=None)


class Subscription:
    """Messages matching a predicate, queued by the receive thread. Use as a context manager."""

    def __init__(self, link: MavlinkLink, predicate: Callable[[Any], bool]) -> None:
        self._link = link
        self.predicate = predicate
        self.queue: queue.Queue[Any] = queue.Queue()

    def get(self, timeout_s: float) -> Any | None:
        try:
            return self.queue.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return None

    def close(self) -> None:
        self._link._unsubscribe(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MavlinkLink:
    """Construct (no I/O), then open(); close() or use as a context manager."""

    def __init__(
        self,
        url: str | LinkUrl,
        *,
        source_system: int | None = None,
        source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        target_system: int | None = None,
        heartbeat_hz: float = 1.0,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url = url if isinstance(url, LinkUrl) else parse_url(url)
        for name, v, lo in (
            ("source_system", source_system, 1),
            ("target_system", target_system, 1),
            ("source_component", source_component, 1),
        ):
            if v is not None and not (isinstance(v, int) and lo <= v <= 255):
                raise BridgeInputError(f"{name} must be an integer in 1..255, got {v!r}")
        if not 0.2 <= heartbeat_hz <= 10.0:
            raise BridgeInputError(f"heartbeat_hz must be in [0.2, 10], got {heartbeat_hz!r}")
        if signing_key is not None and len(signing_key) != 32:
            raise BridgeInputError("signing key must be 32 bytes (64 hex characters)")
        self._source_system = source_system
        self.source_component = source_component
        self._target_system = target_system
        self._heartbeat_period_s = 1.0 / heartbeat_hz
        self._signing_key = signing_key
        self._signing_link_id = signing_link_id
        self._clock = clock
        self.health = LinkHealth(clock)
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._sub_lock = threading.Lock()
        self._subs: list[Subscription] = []
        self._hooks: list[Callable[[Any], None]] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._t_open = 0.0
        self.target_component = 1
        self.autopilot = Autopilot.UNKNOWN
        self.vehicle_type = 0
        self._autopilot_seen = threading.Event()
        self.rx_errors = 0
        self.hook_errors = 0

    # lifecycle
    def open(self) -> MavlinkLink:
        if self._conn is not None:
            return self
        mu = _mav.mavutil()
        kwargs: dict[str, Any] = dict(
            source_system=self._source_system or PROVISIONAL_SYSTEM_ID,
            source_component=self.source_component,
            dialect="all",
            robust_parsing=True,
        )
        try:
            if self.url.kind == "serial":
                conn = mu.mavlink_connection(self.url.device, baud=self.url.baud, **kwargs)
            else:
                conn = mu.mavlink_connection(self.url.pymavlink_device, **kwargs)
        except OSError as exc:
            raise NotConnected(f"cannot open {self.url}: {exc}") from exc
        conn.robust_parsing = True
        conn.mav.robust_parsing = True
        if self._signing_key is not None:
            # allow_unsigned_callback=None: every unsigned or wrongly signed packet is rejected.
            conn.setup_signing(
                self._signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=None,
                link_id=self._signing_link_id,
            )
        self._conn = conn
        self._t_open = self._clock()
        self._stop.clear()
        self._threads = [
            threading.Thread(target=self._rx_loop, name="mavlink-rx", daemon=True),
            threading.Thread(target=self._heartbeat_loop, name="mavlink-heartbeat", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []
        if self._conn is not None:
            try:
                self._conn.close()
            except OSError:
                pass
            self._conn = None

    def __enter__(self) -> MavlinkLink:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._conn is not None

    @property
    def target_system(self) -> int:
        return self._target_system or 0

    @property
    def source_system(self) -> int:
        return self._conn.mav.srcSystem if self._conn is not None else (self._source_system or 0)

    @property
    def mav(self) -> Any:
        """The pymavlink MAVLink object (for *_encode); send with send()."""
        if self._conn is None:
            raise NotConnected("link is not open")
        return self._conn.mav

    def time_boot_ms(self) -> int:
        return int((self._clock() - self._t_open) * 1000) & 0xFFFFFFFF

    # sending
    def send(self, msg: Any) -> None:
        conn = self._conn
        if conn is None:
            raise NotConnected("link is not open")
        with self._send_lock:  # pymavlink's sequence counter and signing state are not thread-safe
            conn.mav.send(msg)

    def send_heartbeat(self) -> None:
        mav = _mav.mavlink()
        self.send(
            mav.MAVLink_heartbeat_message(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
            )
        )

    # receiving
    def add_hook(self, hook: Callable[[Any], None]) -> None:
        """hook(msg) for every good message, on the receive thread (must not block)."""
        self._hooks.append(hook)

    def subscribe(self, predicate: Callable[[Any], bool]) -> Subscription:
        sub = Subscription(self, predicate)
        with self._sub_lock:
            self._subs.append(sub)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._sub_lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def wait_autopilot(self, timeout_s: float) -> Autopilot:
        if self._conn is None:
            raise NotConnected("link is not open")
        if not self._autopilot_seen.wait(timeout_s):
            raise HeartbeatTimeout(f"no autopilot HEARTBEAT on {self.url} within {timeout_s:.1f} s")
        return self.autopilot

    def _is_autopilot_heartbeat(self, msg: Any) -> bool:
        if msg.type in _NOT_VEHICLES or msg.autopilot == MAV_AUTOPILOT_INVALID:
            return False
        return self._target_system is None or msg.get_srcSystem() == self._target_system

    def _rx_loop(self) -> None:
        conn = self._conn
        while not self._stop.is_set():
            try:
                if not conn.select(0.05):
                    continue
                for _ in range(1000):  # bounded, so stop is honoured under a flood
                    msg = conn.recv_msg()
                    if msg is None:
                        break
                    self._dispatch(msg)
            except Exception:  # a socket error or a parser bug must not end the link
                self.rx_errors += 1
                time.sleep(0.01)

    def _dispatch(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self.health.on_bad(signature="signature" in reason.lower())
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self.health.on_message(kind, src, msg.get_seq())
        if kind == "HEARTBEAT":
            try:
                if self._is_autopilot_heartbeat(msg):
                    if not self._autopilot_seen.is_set():
                        self._target_system = src[0]
                        self.target_component = src[1]
                        self.autopilot = Autopilot.from_heartbeat(msg.autopilot)
                        self.vehicle_type = msg.type
                        if self._source_system is None:
                            self._conn.mav.srcSystem = src[0]  # a companion shares its vehicle's system id
                        self._autopilot_seen.set()
                    if src == (self._target_system, self.target_component):
                        self.health.on_heartbeat()
            except Exception:
                self.health.on_bad()
                return
        with self._sub_lock:
            subs = list(self._subs)
        for sub in subs:
            try:
                if sub.predicate(msg):
                    sub.queue.put(msg)
            except Exception:
                pass  # a predicate on a malformed field: not this subscriber's message
        for hook in self._hooks:
            try:
                hook(msg)
            except Exception:
                self.hook_errors += 1

    def from_autopilot(self, msg: Any) -> bool:
        return (
            self._autopilot_seen.is_set()
            and msg.get_srcSystem() == self._target_system
            and msg.get_srcComponent() == self.target_component
        )

    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.send_heartbeat()
            except Exception:
                pass  # udpin before the first packet: no peer address yet
            self._stop.wait(self._heartbeat_period_s)
