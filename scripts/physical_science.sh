#!/usr/bin/env bash
# The physical mode's science runs (docs/results.md: "The physical mode"): the delay and
# radius experiments in the `physical` and `physical-obstacles` settings, and in their
# grid reference `walled-paper` (the same rules without bodies), at the reduced protocol
# (scripts/reduced_sweep.sh). Resumable: a killed run is started again with the same
# command. Processes given the same SHARD share its chunks (each claims a chunk with a
# lock file), so two on a 2-core machine split the work.
#
#   bash scripts/physical_science.sh                       # every setting, in turn
#   bash scripts/physical_science.sh 0/1 walled-paper      # one setting
#   bash scripts/physical_science.sh & bash scripts/physical_science.sh &
set -euo pipefail
cd "$(dirname "$0")/.."
SHARD="${1:-0/1}"
shift || true
SETTINGS=("${@:-physical physical-obstacles walled-paper}")
OUT="${OUT:-runs}"
for SETTING in ${SETTINGS[@]}; do
  bash scripts/reduced_sweep.sh "$SHARD" "$SETTING" "$OUT/science-$SETTING" delay radius
done
