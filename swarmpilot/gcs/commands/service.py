"""`swarmpilot service install`: the swarmpilotd@ systemd unit into place, then daemon-reload."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

UNIT = "swarmpilotd@.service"
SHIPPED_UNIT = Path(__file__).resolve().parents[3] / "config" / "systemd" / UNIT


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("service", help="install the systemd units")
    ssub = p.add_subparsers(dest="service_command", metavar="SUBCOMMAND", required=True)
    ins = ssub.add_parser(
        "install",
        help=f"install {UNIT} (and optionally a vehicle's config) and reload systemd",
        description=f"Copy {UNIT} (config/systemd/) to the unit directory, optionally install a daemon "
        "configuration as /etc/swarmpilot/NAME.yaml after validating it, run `systemctl daemon-reload`, and "
        "with --enable NAME `systemctl enable --now swarmpilotd@NAME`. --dry-run prints every step and "
        "changes nothing. The unit runs ExecStart with --exec (default: the swarmpilotd next to this "
        "Python).",
    )
    ins.add_argument(
        "--unit-dir", default="/etc/systemd/system", metavar="DIR", help="default /etc/systemd/system"
    )
    ins.add_argument(
        "--config", metavar="FILE", help="a swarmpilotd configuration to install (validated first)"
    )
    ins.add_argument("--name", metavar="NAME", help="instance name for --config (default: the file's stem)")
    ins.add_argument("--config-dir", default="/etc/swarmpilot", metavar="DIR", help="default /etc/swarmpilot")
    ins.add_argument(
        "--exec",
        dest="exec_path",
        default=None,
        metavar="PATH",
        help="swarmpilotd executable for ExecStart (default: beside the running Python)",
    )
    ins.add_argument("--enable", metavar="NAME", help="enable and start swarmpilotd@NAME")
    ins.add_argument("--no-reload", action="store_true", help="skip systemctl daemon-reload")
    ins.add_argument("--dry-run", action="store_true", help="print the steps, change nothing")
    ins.set_defaults(func=run_install)


def render_unit(text: str, exec_path: str, config_dir: str) -> str:
    """The shipped unit with ExecStart pointing at this installation and the config directory."""
    out = []
    for line in text.splitlines():
        if line.startswith("ExecStart="):
            line = f"ExecStart={exec_path} --config {config_dir.rstrip('/')}/%i.yaml"
        out.append(line)
    return "\n".join(out) + "\n"


def run_install(args: argparse.Namespace) -> int:
    from swarmpilot.errors import InputError

    if not SHIPPED_UNIT.is_file():
        raise InputError(f"{SHIPPED_UNIT}: the shipped unit is missing (install from a source checkout)")
    exec_path = args.exec_path or str(Path(sys.executable).with_name("swarmpilotd"))
    unit_text = render_unit(SHIPPED_UNIT.read_text(), exec_path, args.config_dir)
    unit_path = Path(args.unit_dir) / UNIT
    copy: tuple[Path, Path] | None = None
    if args.config:
        from swarmpilot.daemon.config import load_daemon_config

        load_daemon_config(args.config)  # ConfigError: one line, nothing installed
        name = args.name or Path(args.config).stem
        copy = (Path(args.config), Path(args.config_dir) / f"{name}.yaml")
    commands: list[list[str]] = []
    if not args.no_reload:
        commands.append(["systemctl", "daemon-reload"])
    if args.enable:
        commands.append(["systemctl", "enable", "--now", f"swarmpilotd@{args.enable}"])
    if not Path(exec_path).exists():
        print(f"warning: {exec_path} does not exist (give --exec)", file=sys.stderr)
    would = "would " if args.dry_run else ""
    print(f"{would}write {unit_path} (ExecStart={exec_path})")
    if not args.dry_run:
        _write(unit_path, unit_text)
    if copy is not None:
        print(f"{would}copy {copy[0]} -> {copy[1]}")
        if not args.dry_run:
            _copy(*copy)
    for cmd in commands:
        print(f"{would}run: {' '.join(cmd)}")
        if args.dry_run:
            continue
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        except FileNotFoundError:
            raise InputError("systemctl not found (not a systemd system?); use --no-reload") from None
        if res.returncode != 0:
            last = (res.stderr.strip().splitlines() or [f"exit status {res.returncode}"])[-1]
            print(f"{' '.join(cmd)} failed: {last}", file=sys.stderr)
            return 1
    return 0


def _write(path: Path, text: str) -> None:
    from swarmpilot.errors import InputError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror}; run with sudo?)") from None


def _copy(src: Path, dst: Path) -> None:
    from swarmpilot.errors import InputError

    try:
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
    except OSError as exc:
        raise InputError(f"{dst}: cannot write ({exc.strerror}; run with sudo?)") from None
