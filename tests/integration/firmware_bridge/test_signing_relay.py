"""MAVLink 2 signing end to end with the simulated PX4 and ArduCopter: a relay stands in for an
autopilot with signing on (it signs what the vehicle sends and passes on only correctly signed
traffic), so the bridge links, commands and configures the vehicle over a signed link, and an
unsigned intruder is rejected."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

KEY = bytes(range(32))


class SigningRelay:
    """vehicle (unsigned UDP) <-> relay <-> bridge (signed); drops unsigned or badly signed input."""

    def __init__(self, vehicle_send_port: int, vehicle_listen_port: int) -> None:
        self.to_vehicle = ("127.0.0.1", vehicle_listen_port)
        self.sim_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_sock.bind(("127.0.0.1", vehicle_send_port))
        self.br_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.br_sock.bind(("127.0.0.1", 0))
        self.port = self.br_sock.getsockname()[1]
        for s in (self.sim_sock, self.br_sock):
            s.settimeout(0.02)
        self.bridge_addr: tuple[str, int] | None = None
        self.from_sim = mavlink.MAVLink(None)
        self.from_sim.robust_parsing = True
        self.signer = mavlink.MAVLink(None)
        self.signer.signing.secret_key = KEY
        self.signer.signing.sign_outgoing = True
        self.signer.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.verifier = mavlink.MAVLink(None)
        self.verifier.robust_parsing = True
        self.verifier.signing.secret_key = KEY
        self.verifier.signing.allow_unsigned_callback = None
        self.plain = mavlink.MAVLink(None)
        self.rejected = 0
        self.forwarded_to_vehicle = 0
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._sim_to_bridge, daemon=True),
            threading.Thread(target=self._bridge_to_sim, daemon=True),
        ]

    def __enter__(self) -> SigningRelay:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.sim_sock.close()
        self.br_sock.close()

    def _repack(self, mav: mavlink.MAVLink, m) -> bytes:
        mav.srcSystem, mav.srcComponent = m.get_srcSystem(), m.get_srcComponent()
        return m.pack(mav)

    def _sim_to_bridge(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.sim_sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            for m in self.from_sim.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA" and self.bridge_addr is not None:
                    self.br_sock.sendto(self._repack(self.signer, m), self.bridge_addr)

    def _bridge_to_sim(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.br_sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            for m in self.verifier.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    self.rejected += 1
                    continue
                self.bridge_addr = addr
                self.sim_sock.sendto(self._repack(self.plain, m), self.to_vehicle)
                self.forwarded_to_vehicle += 1


@pytest.mark.parametrize(
    ("instance", "autopilot", "firmware", "boot_mode", "preflight"),
    [
        (15, "px4", "1.16.0", "AUTO.LOITER", {"COM_OBL_RC_ACT": 5.0}),
        (14, "ardupilot", "4.7.0-dev", "STABILIZE", {"MAV_GCS_SYSID": 15.0, "FS_GCS_ENABLE": 7.0}),
    ],
)
def test_signed_link_commands_the_vehicle_and_unsigned_intruders_are_rejected_both_ways(
    sitl_factory, tools, instance: int, autopilot: str, firmware: str, boot_mode: str, preflight: dict
) -> None:
    sitl = sitl_factory(instance, autopilot)
    with SigningRelay(15540 + sitl.instance, 15580 + sitl.instance) as relay:
        b = tools.connect(sitl, url=f"udpout:127.0.0.1:{relay.port}", signing_key_hex=KEY.hex())
        try:
            assert b.autopilot.value == autopilot and b.info.firmware_version == firmware
            assert b.preflight() == preflight  # signed PARAM_SETs reached the vehicle and were echoed
            assert b.health().signature_rejected == 0
            # An intruder sends unsigned packets to the bridge: a HEARTBEAT claiming armed OFFBOARD...
            intruder = mavlink.MAVLink(None, srcSystem=b.link.target_system, srcComponent=1)
            fake = mavlink.MAVLink_heartbeat_message(2, 12, 128 | 1, 6 << 16, 4, 3).pack(intruder)
            port = b.link._conn.port.getsockname()[1]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                for _ in range(5):
                    s.sendto(fake, ("127.0.0.1", port))
                # ... and an unsigned ARM to the signed side of the vehicle.
                s.sendto(
                    mavlink.MAVLink_command_long_message(
                        b.link.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0
                    ).pack(intruder),
                    ("127.0.0.1", relay.port),
                )
            deadline = time.monotonic() + 10
            while (b.health().signature_rejected < 5 or relay.rejected < 1) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert b.health().signature_rejected >= 5
            assert relay.rejected >= 1
            sitl.wait_sim_s(1.0)
            assert not b.armed and b.mode == boot_mode
            assert not sitl.truth()["armed"]
        finally:
            b.close()
