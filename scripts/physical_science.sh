#!/usr/bin/env bash
# The physical mode's science runs (docs/results.md: "The physical mode"): the delay and
# radius experiments in the `physical` and `physical-obstacles` settings, and in their
# grid reference `walled-paper` (the same rules without bodies), at the reduced protocol
# of results.md's section 5 (3 seeds, 80 training + 50 test episodes, learning_starts
# 500, eps decayed over 50 episodes, one torch thread). Resumable: a killed run is started
# again with the same command. Processes given the same SHARD share its chunks (each
# claims a chunk with a lock file), so two on a 2-core machine split the work.
#
#   bash scripts/physical_science.sh                       # every setting, in turn
#   bash scripts/physical_science.sh 0/1 walled-paper      # one setting
#   bash scripts/physical_science.sh & bash scripts/physical_science.sh &
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/crs-mujoco ] || bash scripts/setup.sh
SHARD="${1:-0/1}"
shift || true
SETTINGS=("${@:-physical physical-obstacles walled-paper}")
OUT="${OUT:-runs}"
for SETTING in ${SETTINGS[@]}; do
  .venv/bin/crs-mujoco sweep delay radius --setting "$SETTING" --seeds 3 \
      --episodes 80 --test-episodes 50 --set dqn.learning_starts=500 \
      --set dqn.eps_decay_episodes=50 --set run.torch_threads=1 --max-runs 60 \
      --quiet --shard "$SHARD" --out "$OUT/science-$SETTING"
done
