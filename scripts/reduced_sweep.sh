#!/usr/bin/env bash
# One sweep at the reduced protocol of docs/results.md's section 5: 3 seeds, 80 training
# + 50 test episodes, learning_starts 500, eps decayed over 50 episodes, one torch
# thread, chunks of at most 60 runs. Resumable: a killed sweep is started again with the
# same command; processes given the same SHARD share its chunks (a lock file per chunk).
#
#   bash scripts/reduced_sweep.sh SHARD SETTING OUT PRESET... [SWEEP OPTIONS]
#   bash scripts/reduced_sweep.sh 0/1 physical runs/science-physical delay radius
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/crs-mujoco ] || bash scripts/setup.sh
SHARD="${1:?usage: scripts/reduced_sweep.sh SHARD SETTING OUT PRESET...}"
SETTING="${2:?setting}"
OUT="${3:?output folder}"
shift 3
exec .venv/bin/crs-mujoco sweep "$@" --setting "$SETTING" --seeds 3 \
    --episodes 80 --test-episodes 50 --set dqn.learning_starts=500 \
    --set dqn.eps_decay_episodes=50 --set run.torch_threads=1 --max-runs 60 \
    --quiet --shard "$SHARD" --out "$OUT"
