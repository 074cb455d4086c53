#!/usr/bin/env bash
# The test command: sets up .venv, lints, runs the whole test suite on every core
# (pytest-xdist, whole files to a worker: module fixtures are built once; at most 4
# workers, TEST_WORKERS=N to choose, 0 for one process). Extra arguments go to pytest.
# pytest's exit code 5 (no tests collected) is a failure here.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh || exit 1
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check crs_mujoco tests benchmarks train analysis || exit 1
workers="${TEST_WORKERS:-$(nproc 2>/dev/null || echo 1)}"
[ "$workers" -gt 4 ] && workers=4
.venv/bin/python -m pytest -q -n "$workers" --dist loadfile "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
