#!/usr/bin/env bash
# Every test: C++ (Catch2 suites and the install/consumer check, through ctest), then the Python
# package built and installed into .venv with pip, tested with pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
bash scripts/build.sh
ctest --test-dir build/cpp --output-on-failure -j "${G3AR_JOBS:-$(nproc)}"
.venv/bin/python -m pip install -q --no-build-isolation .
.venv/bin/python -m pytest tests/python
