"""The simulator as a separate process (its own interpreter, so the bridge under test does not share
a GIL with the physics), on instances 10-19 (DESIGN 8: ports 15540+i / 15580+i)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest

from firmware_bridge import Bridge, BridgeConfig, MapLocalFrame

REPO = Path(__file__).resolve().parents[3]
SPAWN_MAP_M = (3.0, 3.0, 0.0)
WORLD = "version: 1\nbounds: {min_m: [0, 0, 0], max_m: [20, 10, 4]}\nobstacles: []\n"


class SitlProcess:
    """`python -m sitl.cli` for one vehicle at SPAWN_MAP_M; ground truth read from its side channel."""

    def __init__(
        self, workdir: Path, instance: int, autopilot: str = "px4", params: Sequence[str] = ()
    ) -> None:
        if not 10 <= instance <= 19:
            raise ValueError("firmware_bridge tests use sitl instances 10-19")
        self.instance = instance
        self.autopilot = autopilot
        self.workdir = workdir
        self.params = list(params)
        self.truth_path = workdir / f"truth-{instance}.jsonl"
        self.log_path = workdir / f"sitl-{instance}.log"
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"udpin:127.0.0.1:{15540 + self.instance}"

    def start(self) -> SitlProcess:
        world = self.workdir / "world.yaml"
        world.write_text(WORLD)
        cmd = [
            sys.executable,
            "-m",
            "sitl.cli",
            "--world",
            str(world),
            "--first-instance",
            str(self.instance),
            "--spawn",
            f"{SPAWN_MAP_M[0]},{SPAWN_MAP_M[1]}",
            "--ground-truth",
            str(self.truth_path),
            "--no-gcs-link",
        ]
        if self.autopilot != "px4":
            cmd += ["--autopilot", self.autopilot]
        for p in self.params:
            cmd += ["--param", p]
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.log = open(self.log_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None
        self.log.close()

    def truth(self) -> dict:
        """The latest ground-truth row of our vehicle (map frame), t_s in simulation seconds."""
        last = ""
        with open(self.truth_path) as f:
            for line in f:
                if line.endswith("\n"):
                    last = line
        return json.loads(last)["vehicles"][0]

    def wait_sim_s(self, seconds: float, timeout_s: float = 120.0) -> None:
        """Wait `seconds` of simulation time (the simulator may run slower than real time on a busy CPU)."""
        t_end = self.truth()["t_s"] + seconds
        deadline = time.monotonic() + timeout_s
        while self.truth()["t_s"] < t_end:
            if time.monotonic() > deadline:
                raise TimeoutError(f"simulation did not advance {seconds} s within {timeout_s} s")
            time.sleep(0.05)


def bridge_config(sitl: SitlProcess, **kw) -> BridgeConfig:
    """Generous deadlines: the shared test machine may run the simulator well below real time."""
    base = dict(
        url=sitl.url,
        heartbeat_timeout_s=30.0,
        command_timeout_s=10.0,
        command_retry_s=1.0,
        mode_timeout_s=10.0,
        frame=MapLocalFrame(SPAWN_MAP_M),
    )
    base.update(kw)
    return BridgeConfig(**base)


def start_sitl(
    tmp_path: Path, instance: int, autopilot: str = "px4", params: Sequence[str] = ()
) -> SitlProcess:
    s = SitlProcess(tmp_path, instance, autopilot, params).start()
    deadline = time.monotonic() + 60
    while not (s.truth_path.exists() and s.truth_path.stat().st_size > 0):
        if s.proc.poll() is not None:
            raise RuntimeError(f"simulator exited: {s.log_path.read_text()[-2000:]}")
        if time.monotonic() > deadline:
            raise TimeoutError("simulator did not start")
        time.sleep(0.1)
    return s


@pytest.fixture
def sitl_factory(tmp_path: Path) -> Iterator:
    started: list[SitlProcess] = []

    def make(instance: int, autopilot: str = "px4", params: Sequence[str] = ()) -> SitlProcess:
        s = start_sitl(tmp_path, instance, autopilot, params)
        started.append(s)
        return s

    yield make
    for s in started:
        s.stop()


def connected(sitl: SitlProcess, **kw) -> Bridge:
    b = Bridge(bridge_config(sitl, **kw))
    b.connect()
    return b


class Tools:
    """What the tests use (conftest is not importable under --import-mode=importlib)."""

    SPAWN_MAP_M = SPAWN_MAP_M
    start = staticmethod(start_sitl)
    config = staticmethod(bridge_config)
    connect = staticmethod(connected)


@pytest.fixture(scope="session")
def tools() -> type[Tools]:
    return Tools


@pytest.fixture(scope="module")
def px4_ground(tmp_path_factory) -> Iterator[SitlProcess]:
    """One simulated PX4 (instance 10) shared by the tests of a module that never fly it."""
    s = start_sitl(tmp_path_factory.mktemp("px4"), 10)
    yield s
    s.stop()


class ControlLoop:
    """Stands in for the daemon's control loop: calls bridge.set_setpoint(target) every period_s
    (wall clock) on its own thread until paused or stopped."""

    def __init__(self, bridge: Bridge, target, period_s: float = 0.05) -> None:
        import threading

        self.bridge = bridge
        self.target = target
        self.period_s = period_s
        self.running = threading.Event()
        self.running.set()
        self._stop = threading.Event()
        self.errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.running.is_set():
                try:
                    self.bridge.set_setpoint(self.target)
                except BaseException as exc:  # reported by the test
                    self.errors.append(exc)
            self._stop.wait(self.period_s)

    def __enter__(self) -> ControlLoop:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)


Tools.ControlLoop = ControlLoop  # type: ignore[attr-defined]


CHILD_BRIDGE = r"""
import sys, time
sys.path.insert(0, sys.argv[2])
from firmware_bridge import Bridge, BridgeConfig, MapLocalFrame, MapSetpoint
x, y = float(sys.argv[4]), float(sys.argv[5])
cfg = BridgeConfig(url=sys.argv[1], heartbeat_timeout_s=30.0, command_timeout_s=10.0,
                   command_retry_s=1.0, mode_timeout_s=10.0, frame=MapLocalFrame((x, y, 0.0)),
                   offboard_loss_action=sys.argv[3])
b = Bridge(cfg).connect()
b.preflight()
b.takeoff(1.5)
print("READY", flush=True)
while True:
    b.set_setpoint(MapSetpoint((x, y, 1.5), 0.0))
    time.sleep(0.05)
"""


def kill_flying_bridge(sitl: SitlProcess, action: str, expected_mode: str, workdir: Path) -> dict:
    """Fly with a bridge in its own process (preflight with `action`, takeoff to 1.5 m, streaming), SIGKILL
    it, and watch with a second bridge (system id 200, on the vehicle's listen port, so the simulator
    copies its traffic to it) until the autopilot shows expected_mode. Times are simulation seconds."""
    import signal

    script = workdir / "bridge_child.py"
    script.write_text(CHILD_BRIDGE)
    child = subprocess.Popen(
        [sys.executable, str(script), sitl.url, str(REPO), action, str(SPAWN_MAP_M[0]), str(SPAWN_MAP_M[1])],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 240
        line = ""
        while "READY" not in line:
            line = child.stdout.readline()
            assert line or child.poll() is None, "bridge child exited"
            assert time.monotonic() < deadline, "bridge child never took off"
        watch_url = f"udpout:127.0.0.1:{15580 + sitl.instance}"
        with connected(sitl, url=watch_url, source_system=200) as watcher:
            mode_before = watcher.mode
            sitl.wait_sim_s(2.0)
            # a child starved past its stream watchdog has already asked for hold: not this test's path
            assert watcher.mode == mode_before, f"the child bridge left {mode_before} before the kill"
            child.send_signal(signal.SIGKILL)
            child.wait(10)
            out = {
                "mode_before": mode_before,
                "t_kill": sitl.truth()["t_s"],
                "aloft": sitl.truth()["pos_map_m"],
                "est_aloft": watcher.position_map_m(),
            }
            assert watcher.telemetry.wait_for(lambda: watcher.mode == expected_mode, 60.0), watcher.mode
            out["t_switch"] = sitl.truth()["t_s"]
            sitl.wait_sim_s(5.0)
            out["later"] = sitl.truth()
            out["est_later"] = watcher.position_map_m()
        return out
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


Tools.kill_flying_bridge = staticmethod(kill_flying_bridge)  # type: ignore[attr-defined]
