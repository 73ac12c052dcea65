#!/usr/bin/env bash
# The main job: set up .venv if needed, then fly the corridor mission on loopback SITL: the simulated
# PX4s, one swarmpilotd per vehicle, the planner candidates and the ground station as separate
# processes over MAVLink and Zenoh on 127.0.0.1 (`swarmpilot sim run`, about 2 minutes; README.md).
# Writes runs/corridor-<UTC>/summary.json, trajectories.csv, plots and logs (override with OUT=DIR);
# extra arguments go to `swarmpilot sim run` (e.g. --first-instance 30 --zenoh-port 17420 when the
# default ports are taken).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
out=${OUT:-runs/corridor-$(date -u +%Y%m%dT%H%M%SZ)}
exec .venv/bin/swarmpilot sim run config/missions/corridor.yaml --out "$out" "$@"
