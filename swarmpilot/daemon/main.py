"""Entry point of `swarmpilotd --config FILE`: validate the configuration, then run the daemon."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from swarmpilot.errors import ConfigError, InputError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarmpilotd",
        description="swarmpilot vehicle daemon and planner candidate (docs/daemon.md).")
    p.add_argument("--config", required=True, metavar="FILE", help="daemon configuration (YAML)")
    p.add_argument("--check", action="store_true", help="validate the configuration and exit")
    p.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default=None,
                   help="overrides log.level")
    return p


def summary(cfg) -> str:  # noqa: ANN001 - DaemonConfig
    if cfg.is_vehicle:
        role = f"vehicle {cfg.vehicle_id} on {cfg.mavlink.url}"
        if cfg.estimation.source != "autopilot":
            role += f", estimate {cfg.estimation.source}"
    else:
        role = f"planner node {cfg.node_id}"
    cand = f", planner candidate priority {cfg.planner.priority}" if cfg.planner.candidate else ""
    return f"{role}, swarm {cfg.swarm}{cand}"


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from swarmpilot.daemon.config import load_daemon_config

    try:
        cfg = load_daemon_config(args.config)
    except ConfigError as exc:
        print(f"swarmpilotd: {exc}", file=sys.stderr)
        return 2
    if args.check:
        from swarmpilot.comms.zconfig import load_zenoh_config

        try:  # builds the zenoh.Config (file + overrides) without opening anything
            load_zenoh_config(cfg.zenoh_config_file, cfg.zenoh_overrides())
        except ConfigError as exc:
            print(f"swarmpilotd: {args.config}: zenoh: {exc}", file=sys.stderr)
            return 2
        print(f"swarmpilotd: {args.config}: ok: {summary(cfg)}")
        return 0
    level = (args.log_level or cfg.log.level).upper()
    logging.basicConfig(level=level, stream=sys.stderr,
                        format=f"%(asctime)s swarmpilotd[{cfg.node_id}] %(levelname)s %(name)s: %(message)s")
    from swarmpilot.daemon.runtime import run_daemon

    try:
        return run_daemon(cfg)
    except InputError as exc:
        print(f"swarmpilotd: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
