#!/usr/bin/env bash
# Configures and builds the C++ library, tests, benchmarks and examples into build/cpp.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
jobs="${G3AR_JOBS:-$(nproc)}"
cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DG3AR_BUILD_TESTS=ON \
  -DG3AR_BUILD_EXAMPLES=ON >/dev/null
cmake --build build/cpp -j "$jobs"
