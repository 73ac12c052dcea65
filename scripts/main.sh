#!/usr/bin/env bash
# The main job: set up .venv if needed, then fly the corridor mission in the in-process closed-loop
# simulator (planner loop + follower dynamics, no MAVLink; see README.md, "The main job").
# Writes runs/corridor-<UTC>/summary.json, trajectories.csv and plots (override with OUT=DIR);
# extra arguments go to `swarmpilot simulate` (e.g. --seed 3, --no-migration).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
out=${OUT:-runs/corridor-$(date -u +%Y%m%dT%H%M%SZ)}
exec .venv/bin/swarmpilot simulate config/missions/corridor.yaml --out "$out" "$@"
