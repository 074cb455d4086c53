#!/usr/bin/env bash
# The paper's protocol (1000 training + 500 test episodes) in one setting, as the
# committed results under analysis/results/ ran it: Fig. 9 with 5 seeds, then Figs. 5-6
# and 10-14 with 3 seeds as one grid (Figs. 7-8 are delay's tau = 5 cells, in both).
# Run it twice side by side, as shard 0 and shard 1 (one torch thread each: on a 2-core
# machine two one-thread processes train faster than one of two threads,
# docs/performance.md). Every sweep resumes from its rows and chunk checkpoints, so a
# killed run is started again with the same command.
#
#   bash scripts/full_protocol.sh 0 &   bash scripts/full_protocol.sh 1 &
#   SETTING=walled-halfplane OUT=runs/mine bash scripts/full_protocol.sh 0
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/crs-mujoco ] || bash scripts/setup.sh
SHARD="${1:?usage: scripts/full_protocol.sh SHARD (0 or 1)}"
SETTING="${SETTING:-walled-paper}"
OUT="${OUT:-runs}"
SWEEP=(.venv/bin/crs-mujoco sweep --setting "$SETTING" --max-runs 100
       --set run.torch_threads=1 --quiet --shard "$SHARD/2")
"${SWEEP[@]}" delay_one_evader --seeds 5 --out "$OUT/fig9-$SETTING"
"${SWEEP[@]}" r0 radius ratio delay_two_evaders --seeds 3 \
    --rows-from "$OUT/fig9-$SETTING" --out "$OUT/fig5-14-$SETTING"
