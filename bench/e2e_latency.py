"""End-to-end latency: a leader trajectory published on Zenoh -> the SET_POSITION_TARGET_LOCAL_NED that
carries it on each vehicle's MAVLink link; and the CPU used per daemon.

Run: .venv/bin/python bench/e2e_latency.py [--vehicles 4] [--switches 40] [--first-instance 40]

Set-up (all on 127.0.0.1, separate processes): swarmpilot-sitl with the corridor mission's vehicles,
one real swarmpilotd per vehicle (not planner candidates), and between each daemon and its simulated
autopilot a UDP tap in this process that timestamps every SET_POSITION_TARGET_LOCAL_NED (msg 84) the
daemon sends. This process is the ground station (it starts the mission as `mission start` does) and
the elected planner (candidate `bench`, priority 0): it publishes a hover trajectory at the mission's
start every 0.3 s and, once per second, a trajectory whose formation lateral scale toggles between 1.0
and 0.8, which moves every follower's slot sideways by 0.2 * |q| = 8 cm at once. Latency = time of the
first setpoint on the link that responds after the publication - time of the publication (one
clock); responds = moved by > 3 cm or its velocity changed by > 0.05 m/s (the daemon blends a slot
jump in: the command's velocity answers at once, its position follows at the blend rate, which
tapers over the last BLEND_TAU_S, so "moved 3 cm" alone measured the blend, 300 ms, not the link).
Baseline in the same run: the interval between consecutive setpoints on the link (the stream
period bounds how soon a new setpoint can go out). CPU: utime+stime from /proc over the measurement
window, per process, in % of one core.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import statistics
import struct
import sys
import threading
import time
import uuid
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MSG_SET_POSITION_TARGET_LOCAL_NED = 84


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


class Tap:
    """UDP man-in-the-middle: sitl <-> tap <-> daemon; records (time, x, y, z) of every msg 84."""

    def __init__(self, sitl_send_port: int, sitl_listen_port: int, daemon_port: int) -> None:
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the port the simulator sends to
        self.a.bind(("127.0.0.1", sitl_send_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # talks to the daemon
        self.b.bind(("127.0.0.1", 0))
        self.sitl_addr = ("127.0.0.1", sitl_listen_port)
        self.daemon_addr = ("127.0.0.1", daemon_port)
        self.setpoints: list[tuple[float, float, float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Tap:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.a.close()
        self.b.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.a, self.b], [], [], 0.1)
            for s in r:
                try:
                    data, addr = s.recvfrom(4096)
                except OSError:
                    continue
                if s is self.a:
                    self.sitl_addr = addr
                    self.b.sendto(data, self.daemon_addr)
                else:
                    t = time.time()
                    self._scan(t, data)
                    self.a.sendto(data, self.sitl_addr)

    def _scan(self, t: float, data: bytes) -> None:
        i = 0
        while i + 12 <= len(data):
            if data[i] != 0xFD:  # MAVLink 2 only (the daemon speaks 2)
                i += 1
                continue
            n, incompat = data[i + 1], data[i + 2]
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            payload = data[i + 10 : i + 10 + n]
            if msgid == MSG_SET_POSITION_TARGET_LOCAL_NED:
                p = payload + bytes(max(0, 53 - len(payload)))  # trailing zeros are truncated on the wire
                x, y, z, vx, vy, vz = struct.unpack_from("<ffffff", p, 4)
                self.setpoints.append((t, x, y, z, vx, vy, vz))
            i += 10 + n + 2 + (13 if incompat & 1 else 0)


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--switches", type=int, default=40, help="lateral-scale toggles to time")
    ap.add_argument(
        "--first-instance", type=int, default=40, help="sitl instance of the first vehicle (>= 10)"
    )
    ap.add_argument("--out", default=None, help="run directory (logs, configs); default a temp dir")
    a = ap.parse_args()
    if a.first_instance < 10:
        ap.error("--first-instance must be >= 10 (the tap takes the simulator's send ports)")

    import tempfile

    from swarmpilot.comms.convert import trajectory_to_msg
    from swarmpilot.comms.election import Candidate, ElectionParams
    from swarmpilot.comms.election_node import ElectionNode
    from swarmpilot.comms.session import CommsConfig, SwarmSession
    from swarmpilot.comms.zconfig import free_tcp_ports, loopback_overrides
    from swarmpilot.config import load_mission
    from swarmpilot.formation import LeaderSegment
    from swarmpilot.formation import LeaderTrajectory as FT
    from swarmpilot.gcs.board import StatusBoard
    from swarmpilot.gcs.missionctl import MissionStarter, StartTimeouts
    from swarmpilot.gcs.simrun import Supervised, mavlink_ports

    mission_path = ROOT / "config" / "missions" / "corridor.yaml"
    mission = load_mission(mission_path)
    ids = [f.id for f in mission.formation.followers]
    out = Path(a.out or tempfile.mkdtemp(prefix="e2e-"))
    (out / "config").mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    swarm = "e2e" + uuid.uuid4().hex[:6]
    zports = free_tcp_ports(1 + len(ids))
    spawn = mission.spawn_positions_map_m()
    env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1", PYTHONPATH=str(ROOT))
    taps, procs = [], {}
    for k, vid in enumerate(ids):
        inst = a.first_instance + k
        send, listen = mavlink_ports(inst)
        dport = 15700 + inst
        taps.append(Tap(send, listen, dport).start())
        cfg = {
            "version": 1,
            "id": vid,
            "swarm": swarm,
            # a long link_lost_s: on a loaded machine the simulator's heartbeats lag (sim time), which
            # would land the vehicles mid-measurement; the setpoint path measured here is wall-clock
            "mavlink": {"url": f"udpin:127.0.0.1:{dport}", "autopilot": "px4", "link_lost_s": 60.0},
            "frame": {"origin_map_m": [float(x) for x in spawn[k]]},
            "zenoh": {
                "listen": [f"tcp/127.0.0.1:{zports[1 + k]}"],
                "connect": [f"tcp/127.0.0.1:{p}" for p in zports[: 1 + k]],
                "multicast": False,
                "lease_ms": 1000,
            },
            "planner": {"candidate": False},
            "log": {"dir": str(out / "flight")},
        }
        (out / "config" / f"vehicle-{vid}.yaml").write_text(yaml.safe_dump(cfg))
    conf = CommsConfig(swarm=swarm, zenoh_overrides=loopback_overrides(zports[0]))
    rows = []
    with SwarmSession(conf, "bench") as s:
        board = StatusBoard().attach(s)
        node = ElectionNode(s, Candidate(0, "bench"), ElectionParams(settle_s=0.3)).start()
        s.declare_planner_ready("bench", mission.name)  # its hover plan needs no solver
        procs["sitl"] = Supervised(
            "sitl",
            [
                sys.executable,
                "-m",
                "sitl.cli",
                "--mission",
                str(mission_path),
                "--first-instance",
                str(a.first_instance),
                "--no-gcs-link",
            ],
            out / "logs" / "sitl.log",
            env,
        )
        for vid in ids:
            procs[f"vehicle-{vid}"] = Supervised(
                f"vehicle-{vid}",
                [
                    sys.executable,
                    "-m",
                    "swarmpilot.daemon.main",
                    "--config",
                    str(out / "config" / f"vehicle-{vid}.yaml"),
                ],
                out / "logs" / f"vehicle-{vid}.log",
                env,
            )
        scale = [1.0]
        stop = threading.Event()

        def hover(lateral_scale: float):
            ft = FT(
                time.time(),
                tuple(mission.start_pos_m),
                mission.start_yaw_rad,
                (LeaderSegment(120.0, 0.0, 0.0, 0.0),),
            )
            return trajectory_to_msg(
                ft,
                mission.formation,
                epoch=1,
                seq=0,
                planner_id="bench",
                planner_priority=0,
                dt_s=0.25,
                lateral_scale=lateral_scale,
            )

        def publisher() -> None:  # keeps the followers' trajectory fresh (stale after 1 s)
            while not stop.wait(0.3):
                node.publish(hover(scale[0]))

        try:
            threading.Thread(target=publisher, daemon=True).start()
            starter = MissionStarter(
                s,
                board,
                mission,
                StartTimeouts(vehicles_s=120, planner_s=30, ready_s=120, takeoff_s=120, start_s=30),
                say=lambda m: print(f"bench: {m}", file=sys.stderr),
            )
            starter.run()
            time.sleep(3.0)  # settle in the mission state on the hover trajectory
            cpu0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
            w0 = time.time()
            pubs = []
            for _ in range(a.switches):
                scale[0] = 0.8 if scale[0] == 1.0 else 1.0
                msg = hover(scale[0])
                t_pub = time.time()
                in_mission = all(v == "mission" for v in board.lifecycles().values())
                if node.publish(msg) is not None and in_mission:
                    pubs.append(t_pub)  # only while every vehicle follows (a lost link lands them)
                time.sleep(1.0)
            w1 = time.time()
            cpu1 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
            s.send_command("land", "all", timeout_s=2.0)
            time.sleep(1.0)
        finally:
            stop.set()
            for p in procs.values():
                p.stop(30.0)
            node.stop()
            for t in taps:
                t.stop()

    print(
        "\nend-to-end latency: trajectory published -> first responding SET_POSITION_TARGET_LOCAL_NED on the "
        "link "
        f"({len(pubs)} publications, {len(ids)} vehicles; this machine was shared, numbers are noisy)"
    )
    print(
        f"{'vehicle':<9}{'n':>5}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}"
        f"{'setpoint interval p50 ms (baseline)':>38}"
    )
    allv: list[float] = []
    for vid, tap in zip(ids, taps, strict=True):
        sp = [r for r in tap.setpoints if w0 - 1.0 <= r[0] <= w1 + 1.0]
        lat = []
        for t_pub in pubs:
            before = [r for r in sp if r[0] < t_pub]
            after = [r for r in sp if r[0] >= t_pub]
            if not before or not after:
                continue
            x0, v0 = before[-1][1:4], before[-1][4:7]
            for r in after:
                moved = sum((u - v) ** 2 for u, v in zip(r[1:4], x0, strict=True)) ** 0.5 > 0.03
                sped = sum((u - v) ** 2 for u, v in zip(r[4:7], v0, strict=True)) ** 0.5 > 0.05
                if moved or sped:
                    lat.append((r[0] - t_pub) * 1e3)
                    break
        gaps = [(b[0] - a_[0]) * 1e3 for a_, b in zip(sp, sp[1:], strict=False)]
        allv += lat
        rows.append((vid, lat, gaps))
        if lat:
            print(
                f"{vid:<9}{len(lat):>5}{pct(lat, 50):>9.1f}{pct(lat, 99):>9.1f}{max(lat):>9.1f}"
                f"{statistics.median(gaps) if gaps else float('nan'):>38.1f}"
            )
        else:
            print(f"{vid:<9}{0:>5}  (no moved setpoint seen)")
    if allv:
        print(f"{'all':<9}{len(allv):>5}{pct(allv, 50):>9.1f}{pct(allv, 99):>9.1f}{max(allv):>9.1f}")
    print(f"\nCPU over the {w1 - w0:.0f} s window (% of one core)")
    for n in procs:
        print(f"{n:<12}{100 * (cpu1[n] - cpu0[n]) / (w1 - w0):>7.1f}")
    print(f"\nrun directory: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
