#!/usr/bin/env bash
# Set up calib on Debian 12 (as root, or with sudo): apt packages, a virtualenv in .venv, calib and the bond
# model build. Idempotent; the second run only checks (a few seconds).
set -euo pipefail
cd "$(dirname "$0")/.."
APT_PKGS="liggghts libliggghts-dev libopenmpi-dev g++ python3-venv python3-dev"
missing=""
for p in $APT_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing apt packages:$missing"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  $PY -m venv .venv
fi
stamp=".venv/.calib-installed"
want="$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing calib and its Python dependencies into .venv"
  if ! { .venv/bin/python -m pip install -q --upgrade pip && .venv/bin/python -m pip install -q -e '.[dev]'; } \
       > .venv/pip.log 2>&1; then
    tail -20 .venv/pip.log; echo "setup: pip install failed (full log: .venv/pip.log)"; exit 1
  fi
  echo "$want" > "$stamp"
fi
.venv/bin/python -m calib.model.engine >/dev/null
echo "setup: ready ($(.venv/bin/calib --help >/dev/null && echo calib ok), engine $(readlink engine/build/calib-lmp))"
