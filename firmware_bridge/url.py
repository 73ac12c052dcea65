"""MAVLink connection URLs in pymavlink's grammar, validated before any socket is opened."""

from __future__ import annotations

import re
from dataclasses import dataclass

from firmware_bridge.errors import BridgeInputError

_BAUDS = {
    9600,
    19200,
    38400,
    57600,
    115200,
    230400,
    460800,
    500000,
    921600,
    1000000,
    1500000,
    2000000,
    3000000,
}


@dataclass(frozen=True)
class LinkUrl:
    """A parsed connection URL. kind is udpin, udpout, tcp or serial."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def pymavlink_device(self) -> str:
        """The string mavutil.mavlink_connection() expects (baud is passed separately for serial)."""
        if self.kind == "serial":
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return self.pymavlink_device


def _host_port(kind: str, rest: str, url: str) -> LinkUrl:
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host:
        raise BridgeInputError(f"MAVLink URL {url!r}: expected {kind}:HOST:PORT")
    if not re.fullmatch(r"[A-Za-z0-9.\-]+", host):
        raise BridgeInputError(f"MAVLink URL {url!r}: bad host {host!r}")
    if not port_s.isdigit() or not 0 < int(port_s) < 65536:
        raise BridgeInputError(f"MAVLink URL {url!r}: port must be an integer in 1..65535")
    return LinkUrl(kind=kind, host=host, port=int(port_s))


def parse_url(url: str) -> LinkUrl:
    """Parse udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyX:BAUD (DESIGN 8)."""
    if not isinstance(url, str) or not url.strip():
        raise BridgeInputError("MAVLink URL is empty")
    url = url.strip()
    for kind in ("udpin", "udpout", "tcp"):
        if url.startswith(kind + ":"):
            return _host_port(kind, url[len(kind) + 1 :], url)
    if url.startswith("/"):
        device, sep, baud_s = url.rpartition(":")
        if not sep or not device:
            raise BridgeInputError(
                f"MAVLink URL {url!r}: serial devices need a baud rate, e.g. /dev/ttyACM0:921600"
            )
        if not baud_s.isdigit() or int(baud_s) not in _BAUDS:
            raise BridgeInputError(f"MAVLink URL {url!r}: unsupported baud rate {baud_s!r}")
        return LinkUrl(kind="serial", device=device, baud=int(baud_s))
    raise BridgeInputError(
        f"MAVLink URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyX:BAUD"
    )
