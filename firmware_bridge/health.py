"""Link health: heartbeat age, per-message rates, sequence gaps and bad packets, on an injected clock."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class LinkHealthSnapshot:
    t_s: float
    heartbeat_age_s: float  # inf before the first autopilot heartbeat
    received: int  # packets parsed correctly
    dropped: int  # packets missing according to sequence numbers
    bad: int  # packets that failed CRC, framing, signature or decoding
    signature_rejected: int  # subset of bad: unsigned or wrongly signed while signing is on
    rates_hz: dict[str, float]  # per message type over the last window_s

    @property
    def loss_frac(self) -> float:
        total = self.received + self.dropped
        return self.dropped / total if total else 0.0


class LinkHealth:
    """Updated by the receive thread; snapshot() may be called from anywhere."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, window_s: float = 2.0) -> None:
        self._clock = clock
        self._window_s = window_s
        self._lock = threading.Lock()
        self._stamps: dict[str, deque[float]] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self._last_heartbeat_s: float | None = None
        self.received = 0
        self.dropped = 0
        self.bad = 0
        self.signature_rejected = 0

    def on_message(self, msg_type: str, src: tuple[int, int], seq: int) -> None:
        now = self._clock()
        with self._lock:
            self.received += 1
            q = self._stamps.setdefault(msg_type, deque())
            q.append(now)
            while q and q[0] < now - self._window_s:
                q.popleft()
            last = self._last_seq.get(src)
            if last is not None:
                gap = (seq - last - 1) % 256
                if gap < 128:  # a large backwards jump is a reboot or a reordered packet, not loss
                    self.dropped += gap
            self._last_seq[src] = seq

    def on_heartbeat(self) -> None:
        with self._lock:
            self._last_heartbeat_s = self._clock()

    def on_bad(self, signature: bool = False) -> None:
        with self._lock:
            self.bad += 1
            if signature:
                self.signature_rejected += 1

    def rate_hz(self, msg_type: str) -> float:
        return self.snapshot().rates_hz.get(msg_type, 0.0)

    def snapshot(self) -> LinkHealthSnapshot:
        now = self._clock()
        with self._lock:
            rates: dict[str, float] = {}
            for kind, q in self._stamps.items():
                while q and q[0] < now - self._window_s:
                    q.popleft()
                if len(q) >= 2 and q[-1] > q[0]:
                    rates[kind] = (len(q) - 1) / (q[-1] - q[0])
                elif len(q) == 1:
                    rates[kind] = 1.0 / self._window_s
            age = now - self._last_heartbeat_s if self._last_heartbeat_s is not None else float("inf")
            return LinkHealthSnapshot(
                now, age, self.received, self.dropped, self.bad, self.signature_rejected, rates
            )
