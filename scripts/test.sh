#!/usr/bin/env bash
# The test command: sets up .venv, lints, runs the whole test suite on every core
# (pytest-xdist, whole files to a worker: module fixtures are built once; at most 4
# workers, TEST_WORKERS=N to choose, 0 for one process). Extra arguments go to pytest.
# Then the BenchMARL tests (tests/test_benchmarl.py, and tests/test_marl_runs.py: the
# harness's runs, which also call the main env's python on the folders they make) in
# their own env, .venv-benchmarl (scripts/setup_benchmarl.sh; docs/marl.md), where a
# missing benchmarl fails them rather than skipping them; they run every time, whatever
# the arguments.
# pytest's exit code 5 (no tests collected) is a failure here.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh || exit 1
bash scripts/setup_benchmarl.sh || exit 1
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check crs_mujoco tests benchmarks train analysis || exit 1
workers="${TEST_WORKERS:-$(nproc 2>/dev/null || echo 1)}"
[ "$workers" -gt 4 ] && workers=4
.venv/bin/python -m pytest -q -n "$workers" --dist loadfile "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  rc=1
fi
CRS_BENCHMARL_REQUIRED=1 .venv-benchmarl/bin/python -m pytest -q -p no:cacheprovider \
  tests/test_benchmarl.py tests/test_marl_runs.py
brc=$?
if [ "$brc" -eq 5 ]; then
  echo "pytest collected no BenchMARL tests: failing" >&2
  brc=1
fi
[ "$rc" -ne 0 ] && exit "$rc"
exit "$brc"
