"""Deterministic test driver: one simulator on in-memory links, stepped in simulation time."""

from __future__ import annotations

import math
from typing import Any

from sitl.link import mavlink as M
from sitl.simulator import Simulator


class LoopbackPilot:
    """Speaks MAVLink to vehicle `i` of a loopback Simulator and records what comes back."""

    def __init__(self, sim: Simulator, i: int = 0) -> None:
        if sim.transport != "loopback":
            raise ValueError("LoopbackPilot needs Simulator(transport='loopback')")
        self.sim = sim
        self.i = i
        self.link = sim.link(i)
        self.sysid = sim.stacks[i].sysid
        self.received: list[tuple[float, Any]] = []
        self.link.on_message = lambda m: self.received.append((self.sim.t, m))
        self.streaming: tuple | None = None
        self._next_sp = 0.0

    # --- sending ---
    def cmd(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.link.inject(M.MAVLink_command_long_message(self.sysid, 1, command, 0, *p))

    def param_set(self, name: str, wire_value: float, ptype: int) -> None:
        self.link.inject(M.MAVLink_param_set_message(self.sysid, 1, name.encode(), wire_value, ptype))

    def setpoint(self, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), yaw: float = 0.0,
                 yaw_rate: float = 0.0, frame: int = M.MAV_FRAME_LOCAL_NED) -> None:
        self.link.inject(M.MAVLink_set_position_target_local_ned_message(
            int(self.sim.t * 1000), self.sysid, 1, frame, mask, *pos, *vel, *acc, yaw, yaw_rate))

    def stream(self, mask: int | None, **kw: Any) -> None:
        """Start (or with mask=None stop) sending this setpoint at 20 Hz while run() steps."""
        self.streaming = None if mask is None else (mask, kw)
        self._next_sp = self.sim.t

    def run(self, seconds: float) -> None:
        steps = int(round(seconds / self.sim.dt))
        for _ in range(steps):
            if self.streaming is not None and self.sim.t >= self._next_sp - 1e-9:
                self._next_sp += 0.05
                mask, kw = self.streaming
                self.setpoint(mask, **kw)
            self.sim.step()

    # --- reading ---
    def of_type(self, name: str, since: float = -math.inf) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.received if t >= since and m.get_type() == name]

    def acks(self, command: int, since: float = -math.inf) -> list[int]:
        return [m.result for _, m in self.of_type("COMMAND_ACK", since) if m.command == command]

    def texts(self) -> list[str]:
        """STATUSTEXTs with MAVLink 2 chunks (same id) joined."""
        out: list[str] = []
        open_id: dict[int, int] = {}
        for _, m in self.of_type("STATUSTEXT"):
            if m.id and m.id in open_id:
                out[open_id[m.id]] += m.text
            else:
                out.append(m.text)
                if m.id:
                    open_id[m.id] = len(out) - 1
        return out

    def last(self, name: str) -> Any:
        msgs = self.of_type(name)
        return msgs[-1][1] if msgs else None

    def custom_mode(self) -> tuple[int, int]:
        hb = self.sim.stacks[self.i]
        return hb.mode

    def wait_ready(self) -> None:
        self.run(max(0.0, self.sim.configs[self.i].boot_ready_s + 0.2 - self.sim.t))
