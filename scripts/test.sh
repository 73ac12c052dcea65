#!/usr/bin/env bash
# The test command: set up .venv if needed, then run the test suite.
#   scripts/test.sh            fast suite (unit + integration + the CI system tests)
#   scripts/test.sh --slow     also the slow whole-mission system tests
#   scripts/test.sh ARGS...    extra arguments go to pytest
set -uo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh || exit 1
args=()
if [ "${1:-}" = "--slow" ]; then shift; args+=(-m "slow or not slow"); fi
.venv/bin/python -m pytest "${args[@]}" "$@"
rc=$?
if [ $rc -eq 5 ]; then echo "test.sh: no tests were collected; that counts as a failure" >&2; exit 1; fi
exit $rc
