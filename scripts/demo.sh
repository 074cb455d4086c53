#!/usr/bin/env bash
# The main job on a small default: sets up .venv, then plays the greedy rule policy of
# both sides on the default config and prints the SPEC metrics.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
exec .venv/bin/crs-mujoco rollout --episodes 300 --out runs/demo "$@"
