#!/usr/bin/env bash
# Configures and builds the C++ library, tests, benchmarks and examples into build/cpp.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
jobs="${G3AR_JOBS:-$(nproc)}"
# ccache (CMakeLists.txt, G3AR_CCACHE): paths under the checkout are hashed relative to the build
# folder, so pip's build of the Python module reuses these objects.
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$root}"
export CCACHE_DIR="${CCACHE_DIR:-$root/build/ccache}"  # with the build, always writable
# The TorchScript backbone is built when the project's venv has torch (scripts/setup.sh installs
# it); G3AR_WITH_TORCH=OFF skips it.
venv_python="${G3AR_VENV:-$root/.venv}/bin/python"
with_torch="${G3AR_WITH_TORCH:-}"
if [[ -z "$with_torch" ]]; then
  with_torch=OFF
  "$venv_python" -c "import torch" 2>/dev/null && with_torch=ON
fi
cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DG3AR_BUILD_TESTS=ON \
  -DG3AR_BUILD_EXAMPLES=ON -DG3AR_WITH_TORCH="$with_torch" -DG3AR_TORCH_PYTHON="$venv_python" >/dev/null
cmake --build build/cpp -j "$jobs"
