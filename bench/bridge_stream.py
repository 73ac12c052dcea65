"""Setpoint stream jitter and set_setpoint() -> wire latency of firmware_bridge, idle vs CPU busy.

A fake autopilot in its own process sends HEARTBEATs and timestamps every SET_POSITION_TARGET_LOCAL_NED
it receives (CLOCK_MONOTONIC is system-wide, so its stamps compare with ours). The bridge runs its real
link and streamer. Load cases, in one run: idle (baseline); every core busy with a spinning process;
a CPU-bound Python thread in the bridge's own process (GIL contention, like a planner in the daemon).

    nice -n 10 .venv/bin/python bench/bridge_stream.py [--seconds 10] [--samples 150] [--rate-hz 30]

Prints one table: inter-arrival period p50/p99/max at the autopilot, and latency p50/p99 from
set_setpoint() to the send returning and to the autopilot receiving the bytes.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import random
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _autopilot(port: int, ready, results, stop) -> None:  # child process
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as mavlink

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.01)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 1, 3 << 24 | 4 << 16, 3, 3)
    rec: list[tuple[float, float]] = []
    next_hb = 0.0
    ready.set()
    while not stop.is_set():
        now = time.monotonic()
        if now >= next_hb:
            sock.sendto(hb.pack(mav), ("127.0.0.1", port))
            next_hb = now + 0.2
        try:
            data, _ = sock.recvfrom(4096)
        except (TimeoutError, BlockingIOError):
            continue
        t = time.monotonic()
        for m in parser.parse_buffer(data) or []:
            if m.get_msgId() == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                rec.append((t, float(m.x)))
    results.put(rec)


def _spin(stop) -> None:  # child process
    x = 0
    while not stop.is_set():
        for _ in range(100000):
            x += 1


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run_case(name: str, args: argparse.Namespace) -> dict:
    from firmware_bridge import Bridge, BridgeConfig, MapSetpoint

    ctx = mp.get_context("spawn")
    port = _free_port()
    stop, ready, results = ctx.Event(), ctx.Event(), ctx.Queue()
    ap = ctx.Process(target=_autopilot, args=(port, ready, results, stop), daemon=True)
    ap.start()
    ready.wait(30)
    spinners: list = []
    gil_stop = threading.Event()
    if name == "busy cores":
        spinners = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(os.cpu_count() or 2)]
        for p in spinners:
            p.start()
    bridge = Bridge(BridgeConfig(url=f"udpin:127.0.0.1:{port}", stream_rate_hz=args.rate_hz, watchdog_s=60.0))
    send_done: dict[float, float] = {}
    real_send = bridge._send_setpoint

    def timed_send(sp) -> None:  # the moment the bytes left through sendto
        real_send(sp)
        send_done.setdefault(sp.pos_ned_m[0], time.monotonic())

    bridge.streamer._send = timed_send
    if name == "busy GIL thread":

        def burn() -> None:
            x = 0
            while not gil_stop.is_set():
                x += 1

        threading.Thread(target=burn, daemon=True).start()
    try:
        bridge.link.open()
        bridge.link.wait_autopilot(30)
        # 1) period jitter: one setpoint, no updates (watchdog off), streamed for args.seconds
        bridge.streamer.set_setpoint(MapSetpoint((0.0, 0.0, 1.0)), watch=False)
        bridge.streamer.start()
        t_jit0 = time.monotonic()
        time.sleep(args.seconds)
        t_jit1 = time.monotonic()
        # 2) latency: unique setpoints at random moments; matched by their north coordinate
        calls: dict[float, float] = {}
        for k in range(args.samples):
            time.sleep(random.uniform(0.03, 0.09))
            north = 1000.0 + k
            sp = MapSetpoint((0.0, north, 1.0))  # map y is LOCAL_NED north (x)
            calls[north] = time.monotonic()
            bridge.set_setpoint(sp)
        time.sleep(0.5)
    finally:
        bridge.close()
        gil_stop.set()
        stop.set()
        rec = results.get(timeout=30)
        ap.join(10)
        for p in spinners:
            p.join(10)
    t = np.array([r[0] for r in rec if r[1] == 0.0 and t_jit0 + 0.5 <= r[0] <= t_jit1])
    period_ms = np.diff(t) * 1e3
    first_rx: dict[float, float] = {}
    for tr, x in rec:
        if x >= 1000.0 and x not in first_rx:
            first_rx[x] = tr
    lat_wire = np.array([(first_rx[x] - c) * 1e3 for x, c in calls.items() if x in first_rx])
    lat_send = np.array([(send_done[x] - c) * 1e3 for x, c in calls.items() if x in send_done])
    return {
        "case": name,
        "n_periods": len(period_ms),
        "period": np.percentile(period_ms, [50, 99]).tolist() + [float(period_ms.max())],
        "send": np.percentile(lat_send, [50, 99]).tolist(),
        "wire": np.percentile(lat_wire, [50, 99]).tolist(),
        "lost": args.samples - len(lat_wire),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="streaming time for the jitter part, s")
    p.add_argument("--samples", type=int, default=150, help="set_setpoint() calls for the latency part")
    p.add_argument("--rate-hz", type=float, default=30.0, help="stream rate, Hz")
    args = p.parse_args(argv)
    rows = [run_case(c, args) for c in ("idle", "busy cores", "busy GIL thread")]
    nominal = 1e3 / args.rate_hz
    print(
        f"\nfirmware_bridge setpoint stream at {args.rate_hz:g} Hz (nominal period {nominal:.2f} ms), "
        f"{args.seconds:g} s jitter + {args.samples} latency samples per case, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} (other work on the machine is not controlled)"
    )
    print(
        "| case | periods | period p50 ms | period p99 ms | period max ms "
        "| set->send returned p50 ms | p99 ms | set->received p50 ms | p99 ms | lost |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        per, snd, wire = r["period"], r["send"], r["wire"]
        print(
            f"| {r['case']} | {r['n_periods']} | {per[0]:.2f} | {per[1]:.2f} | {per[2]:.2f} "
            f"| {snd[0]:.3f} | {snd[1]:.3f} | {wire[0]:.3f} | {wire[1]:.3f} | {r['lost']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
