"""A stand-in for swarmpilotd in `sim run` plumbing tests: same CLI (--config FILE) and config file, no
autopilot. Vehicles follow the lifecycle rules of docs/daemon.md (tests/integration/comms/node_proc.py
daemon_stub); planner-only nodes are election candidates publishing a moving trajectory."""

from __future__ import annotations

import argparse
import importlib.util
import signal
import sys
import threading
from pathlib import Path

_NODE = Path(__file__).resolve().parents[1] / "comms" / "node_proc.py"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True)
    ap.add_argument("--log-level", default="info")
    args = ap.parse_args()
    from swarmpilot.comms.session import SwarmSession
    from swarmpilot.daemon.config import load_daemon_config

    cfg = load_daemon_config(args.config)
    spec = importlib.util.spec_from_file_location("node_proc", _NODE)
    node = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(node)
    signal.signal(signal.SIGTERM, lambda *_: node.STOP.set())
    threading.Thread(target=lambda: (sys.stdin.read(), None), daemon=True).start()
    with SwarmSession(cfg.comms_config(), cfg.node_id) as s:
        if cfg.is_vehicle:
            node.run_daemon_stub(s, {"node": cfg.node_id, "preflight_s": 0.3, "climb_s": 0.3})
        else:
            node.run_candidate(s, {"node": cfg.node_id, "priority": cfg.planner.priority})
    return 0


if __name__ == "__main__":
    sys.exit(main())
