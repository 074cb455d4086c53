#!/usr/bin/env bash
# Creates .venv-benchmarl (if missing) and installs the package with its benchmarl extra
# and pytest. BenchMARL 1.5.2 needs torchrl < 0.12 while the dev extra's TorchRL tests need
# 0.15, so BenchMARL gets an env of its own (docs/marl.md). Idempotent like setup.sh:
# reinstalls only when pyproject.toml changed since the last install.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
venv=.venv-benchmarl
if [ ! -x "$venv/bin/python" ]; then
  "$PYTHON" -m venv "$venv"
fi
stamp="$venv/.crs-mujoco-installed"
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -e ".[benchmarl]" "pytest>=8"
  echo "$want" > "$stamp"
fi
