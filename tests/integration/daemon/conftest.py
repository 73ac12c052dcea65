"""Shared pieces of the daemon flight tests: a recorder of the daemon's VehicleState samples."""

from __future__ import annotations

import threading
import time

import pytest


class States:
    """The latest VehicleState and the lifecycle states seen, fed by a Zenoh subscription."""

    def __init__(self) -> None:
        self.latest = None
        self.seen: list[str] = []
        self.lock = threading.Lock()

    def __call__(self, st) -> None:
        with self.lock:
            self.latest = st
            if not self.seen or self.seen[-1] != st.lifecycle:
                self.seen.append(st.lifecycle)

    def wait(self, pred, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if self.latest is not None and pred(self.latest):
                    return
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}; lifecycle so far {self.seen}")



@pytest.fixture
def states() -> States:
    return States()
