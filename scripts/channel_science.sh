#!/usr/bin/env bash
# The communication channel's experiments (docs/results.md: "The communication
# channel"): packet loss with and without stale reports, and jitter against a fixed
# delay (presets loss, loss_stale, jitter), in the grid setting `walled-paper` and the
# `physical` setting, at the reduced protocol of results.md's section 5 (3 seeds, 80
# training + 50 test episodes, learning_starts 500, eps decayed over 50 episodes, one
# torch thread). Resumable: a killed run is started again with the same command.
# Processes given the same SHARD share its chunks (each claims a chunk with a lock file),
# so two on a 2-core machine split the work.
#
#   bash scripts/channel_science.sh                       # both settings, in turn
#   bash scripts/channel_science.sh 0/1 physical          # one setting
#   bash scripts/channel_science.sh & bash scripts/channel_science.sh &
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/crs-mujoco ] || bash scripts/setup.sh
SHARD="${1:-0/1}"
shift || true
SETTINGS=("${@:-walled-paper physical}")
OUT="${OUT:-runs}"
for SETTING in ${SETTINGS[@]}; do
  .venv/bin/crs-mujoco sweep loss loss_stale jitter --setting "$SETTING" --seeds 3 \
      --episodes 80 --test-episodes 50 --set dqn.learning_starts=500 \
      --set dqn.eps_decay_episodes=50 --set run.torch_threads=1 --max-runs 60 \
      --quiet --shard "$SHARD" --out "$OUT/channel-$SETTING"
done
