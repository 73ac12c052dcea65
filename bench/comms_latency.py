"""Zenoh messaging benchmark: one-way latency between two processes, codec cost, leader failover.

Run: .venv/bin/python bench/comms_latency.py [--count 1000] [--rate 200] [--failover-runs 5]
Latency: a child process publishes stamped messages (t_s = time.time() at send) on 127.0.0.1; this
process receives them through the real typed subscriber (decode + validation included) and takes
recv - sent (one clock, so no sync error). Baseline in the same run: raw Zenoh bytes of the same
size without the codec. Codec: medians of encode and validated decode, against plain msgpack
decode (no types, no validation). Failover: SIGKILL the leading candidate of three, time until
the follower accepts the next leader's first trajectory.
"""

from __future__ import annotations

import argparse
import importlib.util
import signal
import statistics
import struct
import sys
import threading
import time
import timeit
import uuid
from pathlib import Path

import msgspec

from swarmpilot.comms.codec import Decoder, DropCounters, encode
from swarmpilot.comms.election_node import TrajectoryFollower
from swarmpilot.comms.messages import LeaderTrajectory, VehicleState
from swarmpilot.comms.session import CommsConfig, SwarmSession
from swarmpilot.comms.zconfig import free_tcp_ports, loopback_overrides

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("comms_harness", ROOT / "tests/integration/comms/harness.py")
harness = importlib.util.module_from_spec(_spec)  # type: ignore[arg-type]
_spec.loader.exec_module(harness)  # type: ignore[union-attr]
_nspec = importlib.util.spec_from_file_location("comms_node", ROOT / "tests/integration/comms/node_proc.py")
node = importlib.util.module_from_spec(_nspec)  # type: ignore[arg-type]
_nspec.loader.exec_module(node)  # type: ignore[union-attr]


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def latency(kind: str, count: int, rate: float) -> tuple[list[float], int]:
    ports = free_tcp_ports(3)
    swarm = "bench" + uuid.uuid4().hex[:6]
    sw = harness.Swarm(ports, swarm)
    lat: list[float] = []
    lock = threading.Lock()
    size = len(encode(node.state(1) if kind == "state" else node.trajectory()))
    with SwarmSession(CommsConfig(swarm=swarm, zenoh_overrides=loopback_overrides(ports[0])), "gcs") as s:
        def add(t_sent: float) -> None:
            now = time.time()
            with lock:
                lat.append(now - t_sent)

        if kind == "state":
            s.subscribe_states(lambda m: add(m.t_s))
        elif kind == "trajectory":
            s.subscribe_trajectory(lambda m: add(m.t0_s))
        else:
            def on_raw(smp) -> None:
                add(struct.unpack_from("<d", smp.payload.to_bytes())[0])

            raw_sub = s.zenoh.declare_subscriber(s.keys.root + "/bench/raw", on_raw)  # noqa: F841 (keep it)
        try:
            pub = sw.start("echo_pub", "7", kind=kind, count=count, rate_hz=rate, vid=7, size=size)
            pub.wait_for("done", timeout=count / rate + 30)
            time.sleep(0.2)
        finally:
            sw.stop_all()
    return lat, size


def codec_cost(number: int = 2000) -> list[tuple[str, float, float, float]]:
    rows = []
    for name, msg, cls in (("VehicleState", node.state(1), VehicleState),
                           ("LeaderTrajectory (30 seg)", node.trajectory(30), LeaderTrajectory)):
        data = encode(msg)
        dec = Decoder(cls, DropCounters())

        def med(fn) -> float:
            return statistics.median(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6

        rows.append((name, med(lambda m=msg: encode(m)), med(lambda d=data, dc=dec: dc.decode(d)),
                     med(lambda d=data: msgspec.msgpack.decode(d))))
    return rows


def failover(runs: int, sig: int = signal.SIGKILL) -> list[float]:
    """SIGKILL: the process dies (TCP closes, tokens vanish at once). SIGSTOP: it hangs with its links
    open, so only the 1 s transport lease notices."""
    out = []
    for _ in range(runs):
        ports = free_tcp_ports(6)
        swarm = "fo" + uuid.uuid4().hex[:6]
        sw = harness.Swarm(ports, swarm)
        with SwarmSession(CommsConfig(swarm=swarm, zenoh_overrides=loopback_overrides(ports[0])), "obs") as s:
            got: list[tuple[float, str]] = []

            def on_traj(tr, got=got) -> None:
                got.append((time.time(), tr.planner_id))

            follower = TrajectoryFollower(s, on_traj).start()
            try:
                gcs = sw.start("candidate", "gcs", priority=0)
                sw.start("candidate", "1", priority=1)
                sw.start("candidate", "2", priority=2)
                deadline = time.monotonic() + 15
                while follower.leader_id != "gcs" and time.monotonic() < deadline:
                    time.sleep(0.02)
                time.sleep(0.3)
                t_kill = gcs.kill(sig)
                deadline = time.monotonic() + 15
                while follower.leader_id != "1" and time.monotonic() < deadline:
                    time.sleep(0.005)
                first = next((t for t, p in got if p == "1"), None)
                if first is not None:
                    out.append(first - t_kill)
            finally:
                sw.stop_all()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=1000, help="messages per stream")
    ap.add_argument("--rate", type=float, default=200.0, help="publish rate, Hz")
    ap.add_argument("--failover-runs", type=int, default=5)
    a = ap.parse_args()

    print(f"one-way latency, 2 processes on 127.0.0.1, {a.count} msgs at {a.rate:g} Hz")
    print(f"{'stream':<28}{'bytes':>7}{'n':>7}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    for kind, label in (("raw", "raw zenoh bytes (baseline)"), ("state", "VehicleState"),
                        ("trajectory", "LeaderTrajectory (30 seg)")):
        if kind == "raw":
            size = len(encode(node.trajectory()))
            lat, _ = latency(kind, a.count, a.rate)
        else:
            lat, size = latency(kind, a.count, a.rate)
        ms = [x * 1e3 for x in lat]
        if not ms:
            print(f"{label:<28}{size:>7}{0:>7}  (nothing received)")
            continue
        print(f"{label:<28}{size:>7}{len(ms):>7}{pct(ms, 50):>9.3f}{pct(ms, 99):>9.3f}{max(ms):>9.3f}")

    print("\ncodec cost per message (median of 5 x 2000), microseconds")
    print(f"{'message':<28}{'encode':>9}{'decode+validate':>17}{'plain msgpack decode':>22}")
    for name, enc_us, dec_us, raw_us in codec_cost():
        print(f"{name:<28}{enc_us:>9.2f}{dec_us:>17.2f}{raw_us:>22.2f}")

    if a.failover_runs > 0:
        print("\nfailover of the leader of 3 candidates -> next leader's first trajectory accepted "
              "(target <= 2000 ms)")
        modes = ((signal.SIGKILL, "SIGKILL (dies)"), (signal.SIGSTOP, "SIGSTOP (hangs, lease 1 s)"))
        for sig, label in modes:
            fo = [x * 1e3 for x in failover(a.failover_runs, sig)]
            if fo:
                print(f"{label:<28} runs {len(fo)}/{a.failover_runs}  "
                      f"median {statistics.median(fo):7.1f} ms  max {max(fo):7.1f} ms")
            else:
                print(f"{label:<28} no successful run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
