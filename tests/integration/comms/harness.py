"""Start node_proc.py children on loopback and read their JSON event lines (tests and bench)."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

NODE = Path(__file__).with_name("node_proc.py")


class Proc:
    """One child node. events: every JSON line so far; wait_for() blocks until one matches."""

    def __init__(self, role: str, args: dict) -> None:
        self.role, self.args = role, args
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.popen = subprocess.Popen([sys.executable, str(NODE), role, json.dumps(args)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, env=env)
        self.events: list[dict] = []
        self._q: queue.Queue[dict] = queue.Queue()
        self.stderr: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            self.events.append(ev)
            self._q.put(ev)

    def _read_err(self) -> None:
        assert self.popen.stderr is not None
        for line in self.popen.stderr:
            self.stderr.append(line)

    def wait_for(self, pred: Callable[[dict], bool] | str, timeout: float = 10.0) -> dict:
        if isinstance(pred, str):
            name = pred
            pred = lambda e: e["ev"] == name  # noqa: E731
        for ev in list(self.events):
            if pred(ev):
                return ev
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{self.role} {self.args.get('node')}: no matching event in {timeout} s; "
                                   f"stderr: {''.join(self.stderr[-20:])}")
            try:
                ev = self._q.get(timeout=left)
            except queue.Empty:
                continue
            if pred(ev):
                return ev

    def kill(self, sig: int = signal.SIGKILL) -> float:
        """Send `sig`; returns the wall-clock time just before sending."""
        t = time.time()
        self.popen.send_signal(sig)
        return t

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM (the node closes its session), then SIGKILL if it does not exit."""
        if self.popen.poll() is None:
            try:
                self.popen.send_signal(signal.SIGCONT)
                self.popen.terminate()
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(5)
        return self.popen.returncode


class Swarm:
    """Children that all connect to `hub_port` (the test's own session) and to each other."""

    def __init__(self, ports: list[int], swarm: str) -> None:
        self.ports = ports
        self.swarm = swarm
        self.hub_port = ports[0]
        self._next = 1
        self.procs: list[Proc] = []

    def start(self, role: str, node: str, wait_ready: bool = True, **args: object) -> Proc:
        port = self.ports[self._next]
        self._next += 1
        connect = [self.hub_port] + [p.args["listen"] for p in self.procs if p.popen.poll() is None]
        proc = Proc(role, {"node": node, "swarm": self.swarm, "listen": port, "connect": connect, **args})
        self.procs.append(proc)
        if wait_ready:
            proc.wait_for("ready", timeout=20.0)
        return proc

    def stop_all(self) -> None:
        for p in self.procs:
            p.stop()
