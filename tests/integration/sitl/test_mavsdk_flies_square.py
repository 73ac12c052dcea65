"""Real MAVSDK 4.x (mavsdk.asyncio) and plain pymavlink fly the simulated PX4 over UDP loopback."""

from __future__ import annotations

import asyncio
import math
import os
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl import Simulator  # noqa: E402

ALT_M = 1.5
SQUARE_NED = [(2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]


async def _mavsdk_square(sim: Simulator, port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    out: dict = {"corners": []}
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as m:
        await m.add_any_connection(f"udpin://0.0.0.0:{port}")
        drone = await m.first_autopilot(timeout_s=10.0)
        assert drone is not None, "MAVSDK found no autopilot"
        tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
        for _ in range(40):  # wait until ready (PX4 needs ~2 s after boot)
            h = await tel.health()
            if h.is_armable and h.is_local_position_ok:
                break
            await asyncio.sleep(0.25)
        assert h.is_armable and h.is_local_position_ok
        await act.set_takeoff_altitude(ALT_M)
        await act.arm()
        await act.takeoff()
        for _ in range(60):
            await asyncio.sleep(0.25)
            if -(await tel.position_velocity_ned()).position.down_m > ALT_M - 0.15:
                break
        out["takeoff_alt"] = sim.ground_truth(0).pos_map_m[2]
        await off.set_position_ned(PositionNedYaw(0.0, 0.0, -ALT_M, 0.0))
        await off.start()
        for n, e in SQUARE_NED:
            await off.set_position_ned(PositionNedYaw(n, e, -ALT_M, 0.0))
            # 4 s of simulated time: the shared machine may run the simulator slower than real time.
            await asyncio.to_thread(sim.wait, 4.0, 120.0)
            pv = (await tel.position_velocity_ned()).position
            out["corners"].append((pv.north_m, pv.east_m, pv.down_m))
        await act.land()
        for _ in range(80):
            await asyncio.sleep(0.25)
            if not await tel.armed():
                break
        out["armed_at_end"] = await tel.armed()
    return out


def test_mavsdk_connects_arms_takes_off_flies_a_2m_square_lands_and_disarms() -> None:
    with Simulator(vehicles=[(0.0, 0.0, 0.0)]) as sim:
        res = asyncio.run(_mavsdk_square(sim, 14540))
        gt = sim.ground_truth(0)
    assert res["takeoff_alt"] == pytest.approx(ALT_M, abs=0.3)
    for (n, e), got in zip(SQUARE_NED, res["corners"], strict=True):
        # The estimate tracks the commanded corner (within the step settling after 4 s).
        assert math.hypot(got[0] - n, got[1] - e) < 0.35, (n, e, got)
        assert got[2] == pytest.approx(-ALT_M, abs=0.2)
    assert res["armed_at_end"] is False
    assert gt.landed and not gt.crashed
    assert gt.pos_map_m[2] == pytest.approx(0.0, abs=0.05)


class _PymavlinkPilot:
    """A minimal pymavlink companion: arm, OFFBOARD with pre-stream, square, land, wait for disarm."""

    def __init__(self, sim: Simulator, port: int, sysid: int) -> None:
        self.sim = sim
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=200 + sysid)
        self.sysid = sysid
        self.log: dict = {"corners": [], "acks": []}
        self.error: BaseException | None = None
        self.pos = (0.0, 0.0, 0.0)

    def _pump(self, seconds: float, sp: tuple[float, float, float] | None) -> None:
        """Run for `seconds` of simulated time (the loaded machine may run the simulator slowly)."""
        end = self.sim.t + seconds
        wall_end = time.monotonic() + 20 * seconds
        next_sp = 0.0
        while self.sim.t < end and time.monotonic() < wall_end:
            now = time.monotonic()
            if sp is not None and now >= next_sp:
                next_sp = now + 0.05
                self.conn.mav.set_position_target_local_ned_send(0, self.sysid, 1, 1, 2552, sp[0], sp[1], sp[2],
                                                                 0, 0, 0, 0, 0, 0, 0.0, 0.0)
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            if m is None:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                self.pos = (m.x, m.y, m.z)
            elif m.get_type() == "COMMAND_ACK":
                self.log["acks"].append((m.command, m.result))

    def _cmd(self, command: int, *p: float) -> None:
        pp = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *pp)

    def fly(self) -> None:
        try:
            self.conn.wait_heartbeat(timeout=10)
            self._pump(2.5, None)  # until ready
            hover = (0.0, 0.0, -ALT_M)
            self._pump(1.0, hover)  # pre-stream >= 1 s at 20 Hz
            self._cmd(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
            self._cmd(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self._pump(5.0, hover)
            self.log["hover"] = self.pos
            for n, e in SQUARE_NED:
                self._pump(4.0, (n, e, -ALT_M))
                self.log["corners"].append(self.pos)
            self._cmd(mavutil.mavlink.MAV_CMD_NAV_LAND)
            self._pump(8.0, None)
            hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
            self.log["armed_at_end"] = bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        except BaseException as exc:  # reported by the test thread
            self.error = exc
        finally:
            self.conn.close()


@pytest.mark.slow  # two pilots and the simulator share one process: ~35 s simulated, minutes when loaded
def test_pymavlink_flies_instance_1_while_instance_0_flies() -> None:
    with Simulator(vehicles=[(0.0, 0.0, 0.0), (4.0, 0.0, 0.0)]) as sim:
        pilots = [_PymavlinkPilot(sim, 14540, 1), _PymavlinkPilot(sim, 14541, 2)]
        threads = [threading.Thread(target=p.fly) for p in pilots]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=600)
        gts = [sim.ground_truth(i) for i in range(2)]
        collisions = list(sim.collisions)
    for p, gt in zip(pilots, gts, strict=True):
        assert p.error is None, p.error
        assert (mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) in p.log["acks"]
        assert p.log["hover"][2] == pytest.approx(-ALT_M, abs=0.2)
        for (n, e), got in zip(SQUARE_NED, p.log["corners"], strict=True):
            assert math.hypot(got[0] - n, got[1] - e) < 0.35, (n, e, got)
        assert p.log["armed_at_end"] is False
        assert gt.landed and not gt.crashed
    # Both flew their own square in their own local frame: the true tracks stay 4 m apart.
    assert np.linalg.norm(gts[1].pos_map_m[:2] - gts[0].pos_map_m[:2]) > 3.0
    assert collisions == []
