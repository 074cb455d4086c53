#!/usr/bin/env bash
# The experiments of the paper's future work (docs/results.md: "The communication
# channel", "Heterogeneous teams"): packet loss with and without stale reports and
# jitter against a fixed delay (presets loss, loss_stale, jitter), then the mixed team
# (mixed_team, reusing the channel grid's shared cells), in the grid setting
# `walled-paper` and the `physical` setting, at the reduced protocol
# (scripts/reduced_sweep.sh). Resumable: a killed run is started again with the same
# command. Processes given the same SHARD share its chunks (each claims a chunk with a
# lock file), so two on a 2-core machine split the work.
#
#   bash scripts/channel_science.sh                       # both settings, in turn
#   bash scripts/channel_science.sh 0/1 physical          # one setting
#   bash scripts/channel_science.sh & bash scripts/channel_science.sh &
set -euo pipefail
cd "$(dirname "$0")/.."
SHARD="${1:-0/1}"
shift || true
SETTINGS=("${@:-walled-paper physical}")
OUT="${OUT:-runs}"
for SETTING in ${SETTINGS[@]}; do
  bash scripts/reduced_sweep.sh "$SHARD" "$SETTING" "$OUT/channel-$SETTING" loss loss_stale jitter
  bash scripts/reduced_sweep.sh "$SHARD" "$SETTING" "$OUT/mixed-$SETTING" mixed_team \
      --rows-from "$OUT/channel-$SETTING"
done
