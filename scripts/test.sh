#!/usr/bin/env bash
# Every test: C++ (Catch2 suites and the install/consumer check, through ctest), then the Python
# package built and installed into .venv with pip, tested with pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh --full  # the tests use torch, ray, pycolmap, matplotlib, pytest
bash scripts/build.sh
# The tests write workspaces (each C++ test process removes its own when it passes, pytest keeps
# the failed ones): a full run needs about 4 GB free at its peak. Say so up front rather than fail
# a test halfway with "disk full".
free_gb=$(( $(df --output=avail -k "$root/build" | tail -1) / 1024 / 1024 ))
if (( free_gb < ${G3AR_TEST_MIN_FREE_GB:-5} )); then
  echo "test: only ${free_gb} GB free on $(df --output=target "$root/build" | tail -1); the tests need about 5 GB" \
       "(set G3AR_TEST_MIN_FREE_GB to override)" >&2
  exit 3
fi
echo "test: ${free_gb} GB free"
ctest --test-dir build/cpp --output-on-failure -j "${G3AR_JOBS:-$(nproc)}"
# The Python module's build (build/python-*) takes the objects scripts/build.sh compiled from
# ccache. It must name the same compiler (ccache hashes its name): without CXX, scikit-build-core
# takes Python's sysconfig one (g++ where build/cpp has c++; 13 of 266 hits in CI then).
cxx="$(sed -n 's/^CMAKE_CXX_COMPILER:FILEPATH=//p' build/cpp/CMakeCache.txt)"
CXX="${CXX:-$cxx}" CCACHE_BASEDIR="${CCACHE_BASEDIR:-$root}" CCACHE_DIR="${CCACHE_DIR:-$root/build/ccache}" \
  .venv/bin/python -m pip install -q --no-build-isolation .
if command -v ccache >/dev/null; then
  CCACHE_DIR="${CCACHE_DIR:-$root/build/ccache}" ccache --show-stats | grep -iE "hits|misses" || true
fi
.venv/bin/python -m pytest tests/python
# Fault injection (docs/reliability.md): `g3ar run` on tiny killed with SIGKILL at random moments,
# rerun, exports compared byte for byte with an uninterrupted run's (~5 minutes for 20 points).
.venv/bin/python scripts/fault_inject.py --points "${G3AR_FAULT_POINTS:-20}"
