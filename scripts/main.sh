#!/usr/bin/env bash
# The main job: set up .venv if needed, then run the best end-to-end path that exists today
# on the corridor mission (see README.md, "The main job").
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
exec .venv/bin/swarmpilot config check config/missions/corridor.yaml "$@"
