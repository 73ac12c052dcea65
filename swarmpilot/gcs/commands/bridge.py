"""`swarmpilot bridge check|hop`: bench bring-up of one autopilot link before the first formation flight."""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from swarmpilot.errors import InputError

# What `check` reports, and the MAVLink messages that count as each sensor (PX4 names first).
SENSORS: dict[str, tuple[str, ...]] = {
    "imu": ("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2"),
    "attitude": ("ATTITUDE", "ATTITUDE_QUATERNION"),
    "flow": ("OPTICAL_FLOW_RAD", "OPTICAL_FLOW"),
    "range": ("DISTANCE_SENSOR", "RANGEFINDER"),
    "local_position": ("LOCAL_POSITION_NED",),
}
DEFAULT_REQUIRED = "imu,attitude,local_position"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bridge", help="bring-up tools for the autopilot link (check, hop)")
    bsub = p.add_subparsers(dest="bridge_command", metavar="SUBCOMMAND", required=True)
    check = bsub.add_parser(
        "check",
        help="connect and report autopilot, mode, sensors with rates, battery and link health",
        description="Connect to one autopilot and print what it is (autopilot, firmware, mode, armed), "
        "the sensors it streams with their measured rates, battery and link health. Exits 1 if a "
        "required sensor or the autopilot itself is missing, 2 on bad input.",
    )
    _common(check)
    check.add_argument(
        "--measure-s", type=float, default=3.0, help="how long to measure rates, s (default 3)"
    )
    check.add_argument(
        "--require",
        default=DEFAULT_REQUIRED,
        help=f"comma-separated sensors that must be present, from {','.join(SENSORS)} "
        f"(default {DEFAULT_REQUIRED}; add flow,range for GPS-denied flight)",
    )
    check.set_defaults(func=run_check)
    hop = bsub.add_parser(
        "hop",
        help="arm, take off, hold, land and disarm, printing each step (Ctrl-C lands)",
        description="Preflight (offboard-loss action), arm, take off to --alt above the current position, "
        "hold for --hold-s in offboard (PX4) or GUIDED (ArduPilot), land and disarm. Ctrl-C at any "
        "point lands and waits for the disarm. Exits 0 when landed and disarmed.",
    )
    _common(hop)
    hop.add_argument("--alt", type=float, default=1.5, help="takeoff height above the start, m (default 1.5)")
    hop.add_argument("--hold-s", type=float, default=5.0, help="hover time at the top, s (default 5)")
    hop.add_argument(
        "--offboard-loss",
        choices=("hold", "land"),
        default="hold",
        help="what the autopilot does if this tool dies mid-flight (default hold)",
    )
    hop.set_defaults(func=run_hop)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        required=True,
        metavar="URL",
        help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyX:BAUD",
    )
    p.add_argument("--timeout-s", type=float, default=15.0, help="wait for the autopilot's HEARTBEAT, s")
    p.add_argument("--command-timeout-s", type=float, default=5.0, help="deadline of one command, s")
    p.add_argument(
        "--source-system",
        type=int,
        default=None,
        help="our MAVLink system id (default: the autopilot's, as a companion computer)",
    )
    p.add_argument("--signing-key-hex", default=None, help="MAVLink 2 signing key, 64 hex characters")


def _config(args: argparse.Namespace, **kw: Any) -> Any:
    from firmware_bridge import BridgeConfig

    if not (math.isfinite(args.timeout_s) and args.timeout_s > 0):
        raise InputError(f"--timeout-s must be a positive number, got {args.timeout_s!r}")
    if not (math.isfinite(args.command_timeout_s) and args.command_timeout_s > 0):
        raise InputError(f"--command-timeout-s must be a positive number, got {args.command_timeout_s!r}")
    return BridgeConfig(
        url=args.connect,
        source_system=args.source_system,
        heartbeat_timeout_s=args.timeout_s,
        command_timeout_s=args.command_timeout_s,
        command_retry_s=min(1.0, args.command_timeout_s),
        mode_timeout_s=max(3.0, args.command_timeout_s),
        signing_key_hex=args.signing_key_hex,
        **kw,
    )


def _say(text: str) -> None:
    print(text, flush=True)


def _fmt(x: float, unit: str, digits: int = 2) -> str:
    return "?" if x is None or not math.isfinite(x) else f"{x:.{digits}f} {unit}"


def run_check(args: argparse.Namespace) -> int:
    from firmware_bridge import Bridge, BridgeError
    from firmware_bridge.telemetry import Battery, LandedState, LocalPosition, Rangefinder

    required = [s.strip() for s in args.require.split(",") if s.strip()]
    unknown = [s for s in required if s not in SENSORS]
    if unknown:
        raise InputError(f"--require: unknown sensor {unknown[0]!r} (known: {', '.join(SENSORS)})")
    if not (math.isfinite(args.measure_s) and 0.5 <= args.measure_s <= 60):
        raise InputError(f"--measure-s must be in [0.5, 60], got {args.measure_s!r}")
    bridge = Bridge(_config(args))
    try:
        bridge.connect()
    except BridgeError as exc:
        print(f"swarmpilot bridge check: {exc}", file=sys.stderr)
        return 1
    try:
        time.sleep(args.measure_s)  # rates are measured over the health window (2 s)
        info = bridge.info
        am = bridge.armed_mode
        _say(
            f"autopilot: {info.autopilot.value} (system {bridge.link.target_system}, "
            f"component {bridge.link.target_component}, MAV_TYPE {info.vehicle_type})"
        )
        _say(f"firmware: {info.firmware_version or 'unknown (no AUTOPILOT_VERSION)'}")
        _say(
            f"mode: {bridge.mode or '?'}   armed: {'yes' if bridge.armed else 'no'}   "
            f"system status: {am.system_status if am else '?'}"
        )
        ls = bridge.telemetry.latest(LandedState)
        _say(f"landed state: {ls.state if ls else 'unknown'}")
        h = bridge.health()
        missing: list[str] = []
        _say("sensors:")
        for name, kinds in SENSORS.items():
            rate, kind = max(((h.rates_hz.get(k, 0.0), k) for k in kinds), default=(0.0, kinds[0]))
            present = rate > 0.0
            req = name in required
            if req and not present:
                missing.append(name)
            extra = ""
            if name == "range" and present:
                r = bridge.telemetry.latest(Rangefinder)
                extra = f"  distance {_fmt(r.distance_m, 'm')}" if r else ""
            if name == "local_position" and present:
                lp = bridge.telemetry.latest(LocalPosition)
                p = bridge.position_map_m()
                extra = f"  NED {tuple(round(c, 2) for c in lp.pos_ned_m)}" if lp and p else ""
            status = f"{rate:6.1f} Hz ({kind})" if present else "   missing" + (" (REQUIRED)" if req else "")
            _say(f"  {name:<15}{status}{extra}")
        bat = bridge.telemetry.latest(Battery)
        if bat is None:
            _say("battery: no SYS_STATUS/BATTERY_STATUS")
        else:
            pct = bat.remaining_frac * 100 if math.isfinite(bat.remaining_frac) else math.nan
            _say(f"battery: {_fmt(bat.voltage_v, 'V')}  {_fmt(bat.current_a, 'A')}  {_fmt(pct, '%', 0)}")
        _say(
            f"link: heartbeat age {h.heartbeat_age_s:.2f} s, received {h.received}, dropped {h.dropped} "
            f"({h.loss_frac * 100:.1f} %), bad {h.bad} (signature {h.signature_rejected})"
        )
        refused = [k for k, v in getattr(bridge, "rate_requests", {}).items() if v != "ok"]
        if refused:  # e.g. PX4 has no RAW_IMU, ArduPilot no HIGHRES_IMU: normal
            _say(f"streams the autopilot refused: {', '.join(refused)}")
        if h.heartbeat_age_s > 3.0:
            missing.append("heartbeat")
        if missing:
            print(f"swarmpilot bridge check: missing: {', '.join(missing)}", file=sys.stderr)
            return 1
        _say("check: OK")
        return 0
    finally:
        bridge.close()


def run_hop(args: argparse.Namespace) -> int:
    from firmware_bridge import Bridge, BridgeError

    if not (math.isfinite(args.alt) and 0.3 <= args.alt <= 10.0):
        raise InputError(f"--alt must be in [0.3, 10] m for a bench hop, got {args.alt!r}")
    if not (math.isfinite(args.hold_s) and 0.0 <= args.hold_s <= 600.0):
        raise InputError(f"--hold-s must be in [0, 600] s, got {args.hold_s!r}")
    t0 = time.monotonic()

    def step(text: str) -> None:
        _say(f"[{time.monotonic() - t0:6.1f} s] {text}")

    bridge = Bridge(_config(args, offboard_loss_action=args.offboard_loss), log=step)
    try:
        bridge.connect()
    except BridgeError as exc:
        print(f"swarmpilot bridge hop: {exc}", file=sys.stderr)
        return 1
    code = 0
    try:
        try:
            step(f"connected: {bridge.autopilot.value} {bridge.info.firmware_version}, mode {bridge.mode}")
            bridge.preflight()
            step(f"taking off to {args.alt:.2f} m")
            bridge.takeoff(args.alt)
            step(f"holding for {args.hold_s:g} s in {bridge.mode}")
            end = time.monotonic() + args.hold_s
            while time.monotonic() < end:
                time.sleep(min(0.1, max(0.0, end - time.monotonic())))
            p = bridge.position_map_m()
            step(f"hold done at {tuple(round(c, 2) for c in p) if p else '?'}; landing")
        except KeyboardInterrupt:
            step("Ctrl-C: landing")
            code = 130
        except BridgeError as exc:
            step(f"error: {exc}; landing")
            code = 1
        _land(bridge, step)
    except KeyboardInterrupt:
        step("Ctrl-C again: still landing (the autopilot keeps landing on its own)")
        code = 130
        _land(bridge, step)
    except BridgeError as exc:
        print(f"swarmpilot bridge hop: landing failed: {exc}", file=sys.stderr)
        code = 1
    finally:
        bridge.close()
    if code == 0:
        step("done")
    return code


def _land(bridge: Any, step: Any) -> None:
    if not bridge.armed:
        bridge.streamer.stop()
        step("not armed: nothing to land")
        return
    bridge.land()
    bridge.wait_landed(timeout_s=120.0)
