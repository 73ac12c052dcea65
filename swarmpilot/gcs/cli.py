"""Entry point of the `swarmpilot` CLI: dispatches to one module per top-level command."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from swarmpilot import __version__
from swarmpilot.errors import InputError, NotImplementedYet

# name -> (module under swarmpilot.gcs.commands, one-line help, issue that delivers it).
# Only the chosen command's module is imported, so heavy dependencies load on demand.
COMMANDS: dict[str, tuple[str, str, int]] = {
    "config": ("config_cmd", "validate configuration files and summarise them", 2),
    "plan": ("plan", "plan once from a mission's start and write the plan as JSON", 5),
    "simulate": ("simulate", "fast in-process closed-loop simulation of a mission", 5),
    "eval": ("eval_cmd", "evaluations (the paper's Table I)", 5),
    "sim": ("sim", "the whole system on loopback SITL", 4),
    "mission": ("mission", "start a mission over Zenoh", 4),
    "status": ("status", "live table of vehicles and the leading planner", 4),
    "map": ("map_cmd", "list, add or remove obstacles of the shared map", 4),
    "hold": ("commands_cmd", "command vehicles to hold position", 4),
    "land": ("commands_cmd", "command vehicles to land", 4),
    "abort": ("commands_cmd", "abort the mission", 4),
    "bridge": ("bridge", "bring-up tools for the autopilot link (check, hop)", 7),
    "vision": ("vision", "pattern detection tools (detect, bench)", 3),
    "replay": ("replay", "plot a flight log", 4),
    "service": ("service", "install the systemd units", 4),
}


def _not_yet(name: str, issue: int):
    def run(_args: argparse.Namespace) -> int:
        raise NotImplementedYet(f"'swarmpilot {name}' is not implemented yet (issue {issue})")

    return run


def build_parser(chosen: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarmpilot", description=__doc__)
    parser.add_argument("--version", action="version", version=f"swarmpilot {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    registered: set[str] = set()
    for name, (module_name, help_text, issue) in COMMANDS.items():
        if name == chosen and module_name not in registered:
            try:
                module = importlib.import_module(f"swarmpilot.gcs.commands.{module_name}")
            except ModuleNotFoundError as exc:
                if exc.name != f"swarmpilot.gcs.commands.{module_name}":
                    raise
            else:
                module.register(sub)
                registered.add(module_name)
                if name in sub.choices:
                    continue
        if name not in sub.choices:
            p = sub.add_parser(name, help=help_text, description=help_text)
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            p.set_defaults(func=_not_yet(name, issue))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(chosen if chosen in COMMANDS else None)
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except (InputError, NotImplementedYet) as exc:
        print(f"swarmpilot {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarmpilot {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
