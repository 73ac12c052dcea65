"""Real-time factor of the simulator for 1, 4, 10, 20 vehicles, and MAVLink message rates per vehicle.

Every vehicle hovers in OFFBOARD at 1.5 m on a 20 Hz setpoint stream (handed to the flight stack
directly, so no client's cost is counted). For each fleet size:

  free RTF     simulated seconds per wall second when stepping as fast as possible (median of --repeats);
               >= 1 means the fleet can hold real time on one core
  cpu/sim-s    CPU seconds of this process per simulated second (the same, independent of other load)
  paced RTF    the real-time loop (Simulator.start(), speed factor 1) for --paced-s seconds: achieved
               sim/wall and how often the loop fell behind (late: 50-step catch-up bursts)
  msgs/s/veh   MAVLink messages sent per vehicle per simulated second, all links

Baseline in the same run: a fixed numpy micro-workload (`numpy ops/s`), so numbers from different or
differently loaded machines can be compared; and the 1-vehicle row. Sockets: real UDP sockets on PX4's
ports for instances --first-instance.. (default 0; 10 and more vehicles use 15540+i / 15580+i); with
--no-sockets messages are encoded but not sent. --cameras adds a measurement-level camera ring per
vehicle (4 cameras at 15 Hz, the neighbours' patterns within 8 m, occlusion by obstacles and the other
vehicles' cubes), attached after take-off in the free runs: `measurement` is sitl.cameras.MeasurementFleet
(batched over vehicles, cameras and patterns), `measurement-reference` the original per-pattern path
(sitl.cameras._measure_reference, one call per camera and vehicle) as the baseline. Several modes give
one row each, in the same run.

  nice -n 10 .venv/bin/python bench/sitl_rtf.py                      # 1, 4, 10, 20 vehicles
  nice -n 10 .venv/bin/python bench/sitl_rtf.py --vehicles 10 --no-sockets \
      --cameras none measurement measurement-reference --paced-s 15 --paced-cameras measurement
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sitl import Simulator, SpawnPose  # noqa: E402
from sitl.link import mavlink as M  # noqa: E402

MASK_POS_YAW = 2552


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def numpy_baseline(seconds: float = 0.5) -> float:
    """Small-array numpy operations per second (the simulator's kind of work)."""
    a = np.ones((4, 3))
    b = np.full((4, 3), 0.5)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            a = a * b + b
        a[:] = 1.0
        n += 2000
    return n / (time.perf_counter() - t0)


class ReferenceRing:
    """The original per-vehicle measurement-level ring (baseline): one per-pattern
    sitl.cameras._measure_reference() call per camera, the neighbours' cubes built per frame."""

    def __init__(self, rate_hz: float = 15.0, seed: int = 0, max_range_m: float = 8.0) -> None:
        from swarmpilot.vision.camera import ring_cameras

        self.rate_hz = rate_hz
        self.cams = ring_cameras()
        self.rng = np.random.default_rng(seed)
        self.max_range_m = max_range_m
        self.count = 0

    def update(self, i: int, snap) -> None:
        from sitl.cameras import _reference_ring_measure

        self.last = _reference_ring_measure(self.cams, snap, i, self.rng, self.max_range_m)
        self.count += sum(len(x) for x in self.last)

    def close(self) -> None:
        pass


CAMERA_MODES = ("none", "measurement", "measurement-reference")


def camera_factory(mode: str):
    """CameraSourceFactory for --cameras MODE (None for 'none'); 4 cameras at 15 Hz per vehicle."""
    if mode == "measurement":
        from sitl.cameras import MeasurementFleet

        return MeasurementFleet(rate_hz=15.0).source
    if mode == "measurement-reference":
        return lambda i: ReferenceRing(seed=i)
    return None


def _spawns(n: int) -> list[SpawnPose]:
    cols = int(np.ceil(np.sqrt(n)))
    return [SpawnPose((1.0 + 1.5 * (k % cols), 1.0 + 1.5 * (k // cols), 0.0), 0.0) for k in range(n)]


class Fleet:
    """Arms every vehicle in OFFBOARD and keeps a hover setpoint streaming at 20 Hz (sim time)."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.next_sp = 0.0
        self.msgs = [M.MAVLink_set_position_target_local_ned_message(
            0, st.sysid, 1, M.MAV_FRAME_LOCAL_NED, MASK_POS_YAW, 0.0, 0.0, -1.5, 0, 0, 0, 0, 0, 0, 0.0, 0.0)
            for st in sim.stacks]

    def feed(self) -> None:
        sim = self.sim
        if sim.t >= self.next_sp:
            self.next_sp = sim.t + 0.05
            for i, st in enumerate(sim.stacks):
                st.handle(self.msgs[i], sim.link(i), sim.t)

    def command(self, command: int, *p: float) -> None:
        sim = self.sim
        for i, st in enumerate(sim.stacks):
            args = list(p) + [0.0] * (7 - len(p))
            st.handle(M.MAVLink_command_long_message(st.sysid, 1, command, 0, *args), sim.link(i), sim.t)

    def run(self, sim_s: float) -> None:
        end = self.sim.t + sim_s
        while self.sim.t < end:
            self.feed()
            self.sim.step()

    def take_off(self) -> None:
        self.run(2.5)
        self.command(M.MAV_CMD_DO_SET_MODE, 1, 6)
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.run(4.0)


def _make(n: int, args: argparse.Namespace, mode: str = "none", paced: bool = False) -> Simulator:
    """Paced runs get the cameras from the start (Simulator.open); free runs attach them after take-off."""
    sim = Simulator(vehicles=_spawns(n), first_instance=args.first_instance,
                    camera_factory=camera_factory(mode) if paced else None, seed=1)
    if args.sockets:
        sim.open()
    return sim


def _attach_cameras(sim: Simulator, mode: str) -> None:
    factory = camera_factory(mode)
    if factory is not None:
        sim.cameras = [factory(i) for i in range(sim.n)]
        sim._cam_next = [sim.t] * sim.n


def free_run(n: int, args: argparse.Namespace, mode: str = "none") -> dict:
    rtf, cpu, rates, dets = [], [], [], []
    for _ in range(args.repeats):
        sim = _make(n, args, mode)
        try:
            fleet = Fleet(sim)
            fleet.take_off()
            z = [float(sim.ground_truth(i).pos_map_m[2]) for i in range(n)]
            if min(z) < 1.2:
                raise RuntimeError(f"fleet of {n} did not take off: heights {z}")
            _attach_cameras(sim, mode)
            sent0 = sum(lk.sent for d in sim.links for lk in d.values())
            w0, c0, t0 = time.perf_counter(), _cpu(), sim.t
            fleet.run(args.sim_s)
            w, c, s = time.perf_counter() - w0, _cpu() - c0, sim.t - t0
            sent = sum(lk.sent for d in sim.links for lk in d.values()) - sent0
            dets.append(sum(cam.count for cam in sim.cameras) / s / n)
        finally:
            sim.close()
        rtf.append(s / w)
        cpu.append(c / s)
        rates.append(sent / s / n)
    return {"rtf": statistics.median(rtf), "cpu": statistics.median(cpu), "rate": statistics.median(rates),
            "cpu_all": cpu, "dets": statistics.median(dets)}


def paced_run(n: int, args: argparse.Namespace, mode: str = "none") -> dict:
    """Real-time loop in its thread; setpoints come from this thread every 50 ms of wall time."""
    sim = _make(n, args, mode, paced=True)
    sim.close()  # start() opens again
    fleet = Fleet(sim)
    sim.start()
    try:
        t_end = time.monotonic() + 10 * (args.paced_s + 6.5)
        armed_at = None
        while time.monotonic() < t_end and sim.t < args.paced_s + 6.5:
            with sim._lock:
                fleet.feed()
                if armed_at is None and sim.t > 2.5:
                    fleet.command(M.MAV_CMD_DO_SET_MODE, 1, 6)
                    fleet.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                    armed_at = sim.t
            time.sleep(0.02)
        stats = dict(sim.stats)
        flying = sum(1 for i in range(n) if sim.ground_truth(i).pos_map_m[2] > 1.0)
        # why a vehicle is not flying: never armed, or an offboard-loss failsafe (setpoints starved)
        why = {"armed": sum(st.armed for st in sim.stacks),
               "failsafe": sum(getattr(st, "failsafe_mode", None) is not None for st in sim.stacks),
               "armed_at_s": armed_at}
    finally:
        sim.stop()
    return {"rtf": stats["sim_s"] / max(stats["wall_s"], 1e-9), "late": stats["late_steps"], "flying": flying,
            **why}


def per_message_rates(args: argparse.Namespace) -> list[tuple[str, float]]:
    """Messages per second by type, companion link of one hovering vehicle (defaults, no requests)."""
    sim = Simulator(vehicles=_spawns(1), transport="udp", first_instance=args.first_instance)
    fleet = Fleet(sim)
    fleet.take_off()
    before = dict(sim.link(0).sent_by_id)
    t0 = sim.t
    fleet.run(10.0)
    dt = sim.t - t0
    out = []
    for mid, k in sorted(sim.link(0).sent_by_id.items()):
        rate = (k - before.get(mid, 0)) / dt
        if rate > 0:
            out.append((M.mavlink_map[mid].msgname, rate))
    return sorted(out, key=lambda r: -r[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[1, 4, 10, 20])
    ap.add_argument("--sim-s", type=float, default=10.0, help="simulated seconds measured per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--paced-s", type=float, default=0.0,
                    help="also run the real-time loop for this many simulated seconds after take-off")
    ap.add_argument("--first-instance", type=int, default=0)
    ap.add_argument("--no-sockets", dest="sockets", action="store_false")
    ap.add_argument("--cameras", nargs="+", choices=CAMERA_MODES, default=["none"],
                    help="camera modes to measure, one table row per mode and fleet size "
                         "(measurement-reference: the per-pattern baseline)")
    ap.add_argument("--paced-cameras", nargs="+", choices=CAMERA_MODES, default=None,
                    help="camera modes that also get the paced run (default: all of --cameras)")
    ap.add_argument("--no-rates", dest="rates", action="store_false", help="skip the per-message rates")
    args = ap.parse_args(argv)
    paced_modes = args.cameras if args.paced_cameras is None else args.paced_cameras
    print(f"numpy ops/s (baseline, this machine now): {numpy_baseline():.3g}")
    print(f"sockets: {args.sockets}, cameras: {' '.join(args.cameras)}, "
          f"{args.sim_s:g} sim s x {args.repeats} repeats (medians)")
    print()
    print("| vehicles | cameras | free RTF | cpu s per sim s (repeats) | detections/s per vehicle "
          "| msgs/s per vehicle | paced RTF | late bursts |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.vehicles:
        for mode in args.cameras:
            r = free_run(n, args, mode)
            paced = paced_run(n, args, mode) if args.paced_s > 0 and mode in paced_modes else None
            pc = f"{paced['rtf']:.2f} ({paced['flying']}/{n} flying)" if paced else "-"
            if paced and paced["flying"] < n:
                pc += (f" [armed {paced['armed']}, failsafe {paced['failsafe']}, "
                       f"arm sent at {paced['armed_at_s']}]")
            late = str(paced["late"]) if paced else "-"
            reps = " ".join(f"{c:.2f}" for c in r["cpu_all"])
            dets = f"{r['dets']:.0f}" if mode != "none" else "-"
            print(f"| {n} | {mode} | {r['rtf']:.2f} | {r['cpu']:.3f} ({reps}) | {dets} | {r['rate']:.0f} "
                  f"| {pc} | {late} |", flush=True)
    if not args.rates:
        return 0
    print()
    print("Companion-link messages of one hovering vehicle (default streams), per second:")
    print(", ".join(f"{name} {rate:.1f}" for name, rate in per_message_rates(args)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
