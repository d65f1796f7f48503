#!/usr/bin/env bash
# Set up a fresh machine: OpenFOAM (Debian's openfoam package, ESI v1912) and this package in ./.venv.
#   scripts/install.sh          runtime only
#   scripts/install.sh --test   with the test extra (pytest, hypothesis, ruff)
#   COSIM_SKIP_OPENFOAM=1 scripts/install.sh   Python package only (swelling-only scenes still run)
set -euo pipefail
cd "$(dirname "$0")/.."

extra=""
[[ "${1:-}" == "--test" ]] && extra="[test]"

if [[ "${COSIM_SKIP_OPENFOAM:-0}" != "1" ]] && ! command -v simpleFoam >/dev/null 2>&1; then
    SUDO=""
    [[ "$(id -u)" != "0" ]] && SUDO="sudo"
    echo "installing OpenFOAM (apt-get install openfoam) ..."
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq openfoam >/dev/null
fi

PY="${PYTHON:-python3}"
[[ -x .venv/bin/python ]] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e ".${extra}"
echo "ready: $(.venv/bin/cosim doctor 2>&1 | head -1 || true)"
