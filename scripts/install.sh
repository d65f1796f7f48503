#!/usr/bin/env bash
# Set up a fresh machine: OpenFOAM (Debian's openfoam package, ESI v1912) and this package in ./.venv.
#   scripts/install.sh          runtime only
#   scripts/install.sh --test   with the test extra (pytest, hypothesis, ruff)
#   COSIM_SKIP_OPENFOAM=1 scripts/install.sh   Python package only (swelling-only scenes still run)
#   COSIM_SKIP_NATIVE=1 scripts/install.sh     without the function object of live runs (no OpenFOAM source download)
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
# cosim's OpenFOAM function object for live runs (fluid.mesh_motion = "live", cosim.foam.live), compiled
# against the headers of the installed package's own source (Debian ships no headers): deb-src entries made
# from the machine's own apt sources, then `apt-get source --download-only openfoam` inside python -m cosim.foam.native.
# Without it everything else works; a live scene then says how to build it.
if [[ "${COSIM_SKIP_OPENFOAM:-0}" != "1" && "${COSIM_SKIP_NATIVE:-0}" != "1" ]] && command -v simpleFoam >/dev/null 2>&1; then
    SUDO=""
    [[ "$(id -u)" != "0" ]] && SUDO="sudo"
    if ! apt-get source --download-only --print-uris openfoam >/dev/null 2>&1; then
        # the machine's own apt entries repeated as deb-src (the same mirror, no host named here)
        .venv/bin/python -m cosim.foam.native --apt-source-entries \
            | $SUDO tee /etc/apt/sources.list.d/cosim-openfoam-src.sources >/dev/null
        $SUDO apt-get update -qq || true
    fi
    command -v g++ >/dev/null 2>&1 || DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq g++ >/dev/null || true
    .venv/bin/python -W ignore::RuntimeWarning -m cosim.foam.native || echo "warning: cosim's function object was not built (live runs unavailable)"
fi
echo "ready: $(.venv/bin/cosim doctor 2>&1 | head -1 || true)"
