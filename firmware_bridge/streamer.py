"""Offboard setpoint streamer: resends the latest setpoint at a fixed rate on its own thread,
with a watchdog that turns a stalled control loop into a position hold."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from firmware_bridge.errors import BridgeInputError
from firmware_bridge.frames import LocalNedSetpoint, MapLocalFrame, MapSetpoint

MIN_RATE_HZ = 20.0  # PX4 leaves OFFBOARD when setpoints come slower than ~2 Hz; stay well above.


@dataclass(frozen=True)
class StreamerStats:
    sent: int
    updates: int
    stalls: int
    stalled: bool
    send_errors: int
    last_update_age_s: float  # inf before the first setpoint


class SetpointStreamer:
    """set_setpoint() from the control loop; a thread sends the latest one every 1/rate_hz s.

    If no new setpoint arrives for watchdog_s, the streamer switches to holding the last
    position (zero velocity and acceleration) and calls on_stall once; the caller uses it to
    request the autopilot's hold mode. A new setpoint clears the stall (the mode is not changed
    back: re-entering offboard is an explicit decision of the caller).

    send must be quick and thread-safe. on_stall runs on the streamer thread, so it must not
    block (hand the mode change to another thread).
    """

    def __init__(
        self,
        send: Callable[[LocalNedSetpoint], None],
        frame: MapLocalFrame | None = None,
        *,
        rate_hz: float = 30.0,
        watchdog_s: float = 0.5,
        on_stall: Callable[[LocalNedSetpoint], None] | None = None,
        send_on_update: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not MIN_RATE_HZ <= rate_hz <= 200.0:
            raise BridgeInputError(f"stream rate_hz must be in [{MIN_RATE_HZ:g}, 200], got {rate_hz!r}")
        if not 0.05 <= watchdog_s <= 60.0:
            raise BridgeInputError(f"watchdog_s must be in [0.05, 60], got {watchdog_s!r}")
        self._send = send
        self.frame = frame or MapLocalFrame()
        self.period_s = 1.0 / rate_hz
        self.watchdog_s = watchdog_s
        self._on_stall = on_stall
        self._send_on_update = send_on_update
        self._clock = clock
        self._lock = threading.Lock()
        self._current: LocalNedSetpoint | None = None
        self._update_t: float | None = None
        self._stalled = False
        self._watch = True
        self._sent = 0
        self._updates = 0
        self._stalls = 0
        self._send_errors = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # control-loop side
    def set_setpoint(self, sp: MapSetpoint, *, watch: bool = True) -> None:
        """Latest map-frame setpoint; converted to LOCAL_NED now, sent by the streamer thread.
        watch=False exempts it from the watchdog: a fixed hold point the bridge itself keeps
        (pre-stream, top of a takeoff), not the output of a control loop that may stall."""
        self.set_local_setpoint(self.frame.to_local(sp), watch=watch)

    def set_local_setpoint(self, sp: LocalNedSetpoint, *, watch: bool = True) -> None:
        with self._lock:
            self._current = sp
            self._update_t = self._clock()
            self._watch = watch
            self._updates += 1
            self._stalled = False
        if self._send_on_update:
            self._wake.set()

    def freeze(self) -> None:
        """Keep sending the current setpoint without the watchdog (the caller has handed control
        to an autopilot mode, e.g. landing, and will not update it any more)."""
        with self._lock:
            self._watch = False

    @property
    def current(self) -> LocalNedSetpoint | None:
        with self._lock:
            return self._current

    @property
    def stalled(self) -> bool:
        with self._lock:
            return self._stalled

    def stats(self) -> StreamerStats:
        with self._lock:
            age = self._clock() - self._update_t if self._update_t is not None else float("inf")
            return StreamerStats(
                self._sent, self._updates, self._stalls, self._stalled, self._send_errors, age
            )

    # streamer side
    def tick(self) -> LocalNedSetpoint | None:
        """One period's work: apply the watchdog and send the setpoint. Returns what was sent."""
        now = self._clock()
        stall_sp = None
        with self._lock:
            sp = self._current
            if sp is None:
                return None
            if (
                self._watch
                and not self._stalled
                and self._update_t is not None
                and now - self._update_t > self.watchdog_s
            ):
                self._stalled = True
                self._stalls += 1
                self._current = sp = sp.holding()
                stall_sp = sp
        if stall_sp is not None and self._on_stall is not None:
            try:
                self._on_stall(stall_sp)
            except Exception:
                pass  # the stream must go on whatever the hold request does
        try:
            self._send(sp)
        except Exception:
            with self._lock:
                self._send_errors += 1
            return None
        with self._lock:
            self._sent += 1
        return sp

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="setpoint-streamer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None

    def __enter__(self) -> SetpointStreamer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        # Absolute deadlines, so the period does not drift with the time spent sending.
        next_t = self._clock()
        while not self._stop.is_set():
            delay = next_t - self._clock()
            woke = self._wake.wait(timeout=delay) if delay > 0 else self._wake.is_set()
            if self._stop.is_set():
                break
            if woke:
                self._wake.clear()
            self.tick()
            now = self._clock()
            next_t = now + self.period_s if woke else next_t + self.period_s
            if next_t < now:  # overran (CPU starved): resynchronise instead of bursting
                next_t = now + self.period_s
