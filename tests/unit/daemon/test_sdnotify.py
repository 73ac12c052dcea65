"""sd_notify datagrams reach a socket that stands in for systemd, and their absence is harmless."""

import os
import socket

from swarmpilot.daemon.sdnotify import SystemdNotifier


def test_notifier_sends_ready_watchdog_and_stopping_to_notify_socket(tmp_path):
    path = str(tmp_path / "notify.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(2.0)
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(os.getpid())}
    with SystemdNotifier(env) as n:
        assert n.enabled and n.watchdog_period_s == 3.0
        assert n.ready("link up")
        assert n.watchdog()
        assert n.stopping()
    got = [server.recv(256).decode() for _ in range(3)]
    server.close()
    assert got == ["READY=1\nSTATUS=link up", "WATCHDOG=1", "STOPPING=1"]


def test_notifier_without_systemd_is_disabled_and_sends_nothing():
    with SystemdNotifier({}) as n:
        assert not n.enabled
        assert n.watchdog_period_s is None
        assert not n.ready()
        assert n.sent == 0


def test_watchdog_meant_for_another_process_is_ignored():
    n = SystemdNotifier({"NOTIFY_SOCKET": "/nonexistent", "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"})
    assert n.watchdog_period_s is None


def test_a_vanished_notify_socket_is_counted_not_raised(tmp_path):
    with SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")}) as n:
        assert not n.watchdog()
        assert n.errors == 1
