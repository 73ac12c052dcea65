"""`swarmpilot bridge check|hop` as a user runs them, against the simulated autopilot."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarmpilot.gcs.cli", "bridge", *args]


def _run(*args: str, timeout: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run(_cli(*args), capture_output=True, text=True, timeout=timeout, cwd=REPO)


def test_bridge_check_prints_autopilot_firmware_mode_sensors_battery_and_link_health(px4_ground) -> None:
    r = _run(
        "check",
        "--connect",
        px4_ground.url,
        "--timeout-s",
        "30",
        "--command-timeout-s",
        "10",
        "--require",
        "imu,attitude,flow,range,local_position",
    )
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    assert "autopilot: px4 (system 11" in out
    assert "firmware: 1.16.0" in out
    assert "mode: AUTO.LOITER   armed: no" in out
    for sensor in ("imu", "attitude", "flow", "range", "local_position"):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(sensor))
        assert " Hz (" in line, line
    assert "battery: 16.80 V" in out  # 4S at full charge
    assert "link: heartbeat age" in out and "check: OK" in out


def test_bridge_check_exits_1_with_one_line_when_no_autopilot_answers() -> None:
    r = _run("check", "--connect", "udpin:127.0.0.1:15554", "--timeout-s", "1.5")  # instance 14: no sim
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "no autopilot HEARTBEAT" in r.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["check", "--connect", "udp:nowhere"], "URL"),
        (["check", "--connect", "udpin:127.0.0.1:15554", "--require", "gps"], "unknown sensor"),
        (["hop", "--connect", "udpin:127.0.0.1:15554", "--alt", "40"], "--alt"),
    ],
)
def test_bridge_commands_reject_bad_input_with_exit_2_and_one_line(args: list[str], needle: str) -> None:
    r = _run(*args, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert needle in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr


@pytest.mark.slow
def test_bridge_hop_arms_takes_off_holds_lands_and_disarms(sitl_factory) -> None:
    sitl = sitl_factory(14)
    r = _run(
        "hop",
        "--connect",
        sitl.url,
        "--alt",
        "1.5",
        "--hold-s",
        "3",
        "--timeout-s",
        "30",
        "--command-timeout-s",
        "10",
        timeout=400,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    for step in (
        "preflight: COM_OBL_RC_ACT=5",
        "mode OFFBOARD confirmed",
        "armed",
        "holding for 3 s in OFFBOARD",
        "landing",
        "landed and disarmed",
        "done",
    ):
        assert step in r.stdout, (step, r.stdout)
    assert re.search(r"at altitude 1\.(4[5-9]|5[0-5]) m", r.stdout), r.stdout  # 1.5 m above the start
    truth = sitl.truth()
    assert not truth["armed"] and not truth["crashed"]
    assert truth["pos_map_m"][2] == pytest.approx(0.0, abs=0.05)


@pytest.mark.slow
@pytest.mark.parametrize(("instance", "autopilot"), [(15, "px4"), (19, "ardupilot")])
def test_ctrl_c_during_a_hop_lands_and_disarms(sitl_factory, instance: int, autopilot: str) -> None:
    sitl = sitl_factory(instance, autopilot)
    p = subprocess.Popen(
        _cli(
            "hop",
            "--connect",
            sitl.url,
            "--alt",
            "1.5",
            "--hold-s",
            "300",
            "--timeout-s",
            "30",
            "--command-timeout-s",
            "10",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
    )
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 300
        while not any("holding for" in ln for ln in lines):
            ln = p.stdout.readline()
            assert ln or p.poll() is None, "".join(lines)
            lines.append(ln)
            assert time.monotonic() < deadline, "".join(lines)
        assert sitl.truth()["pos_map_m"][2] > 1.2
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    text = "".join(lines) + out
    assert p.returncode == 130, text
    assert "Ctrl-C: landing" in text and "landed and disarmed" in text
    truth = sitl.truth()
    assert not truth["armed"] and truth["pos_map_m"][2] == pytest.approx(0.0, abs=0.05)
