#!/usr/bin/env bash
# The main job on a small default: sets up .venv, trains a small CRS-DQN run (two
# pursuers against the greedy rule evader in the walled arena), tests it, and tests the
# random and rule pursuers on the same test episodes for comparison.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
out="${1:-runs/demo}"
.venv/bin/crs-mujoco train --preset smoke --out "$out"
for p in random rule; do
  echo "--- $p pursuers on the same test episodes"
  .venv/bin/crs-mujoco eval --run "$out" --pursuer-policy "$p" --quiet
done
