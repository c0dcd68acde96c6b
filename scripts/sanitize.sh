#!/usr/bin/env bash
# The C++ suites under AddressSanitizer + UndefinedBehaviorSanitizer (docs/reliability.md):
# configures build/sanitize with Clang, -fsanitize=address,undefined (a report stops the test:
# no recovery, leaks included) and libFuzzer's instrumentation (the same build makes the fuzz
# targets of scripts/fuzz.sh), builds, and runs ctest there.
#   bash scripts/sanitize.sh                      # every C++ suite
#   G3AR_SANITIZE_SUITES="core io" bash scripts/sanitize.sh   # only these suites (CI's subset)
#   G3AR_SANITIZE_EXCLUDE='tiny survey' bash scripts/sanitize.sh  # leave out the tests matching this
#   bash scripts/sanitize.sh -R 'ply|plan'        # more ctest arguments narrow it further
#   G3AR_SANITIZE_BUILD_ONLY=1 bash scripts/sanitize.sh       # build only (scripts/fuzz.sh)
# With torch in the venv (or G3AR_WITH_TORCH=ON) the TorchScript backbone, its suite and the
# TorchScript contract's fuzz target are built too; G3AR_WITH_TORCH=OFF leaves them out.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
G3AR_SETUP_SANITIZERS=1 bash scripts/setup.sh >/dev/null
build="${G3AR_SANITIZE_BUILD:-build/sanitize}"
jobs="${G3AR_JOBS:-$(nproc)}"
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$root}"
export CCACHE_DIR="${CCACHE_DIR:-$root/build/ccache}"
venv_python="${G3AR_VENV:-$root/.venv}/bin/python"
with_torch="${G3AR_WITH_TORCH:-}"
if [[ -z "$with_torch" ]]; then
  with_torch=OFF
  "$venv_python" -c "import torch" 2>/dev/null && with_torch=ON
fi
# -O1 with line tables: sanitizer reports name file and line at a fraction of -O0's run time;
# asserts stay on (no NDEBUG: Eigen's bounds checks run too). No link checks (a stage library
# linked alone lacks the sanitizer runtime), no examples, no Python module.
cmake -S . -B "$build" -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only" -DG3AR_SANITIZE=address,undefined \
  -DG3AR_BUILD_FUZZERS=ON -DG3AR_BUILD_TESTS=ON -DG3AR_LINK_CHECKS=OFF -DG3AR_BUILD_EXAMPLES=OFF \
  -DG3AR_WITH_TORCH="$with_torch" -DG3AR_TORCH_PYTHON="$venv_python" >/dev/null
suites=(${G3AR_SANITIZE_SUITES:-})
if [[ -n "${G3AR_SANITIZE_TARGETS:-}" ]]; then  # scripts/fuzz.sh: the fuzz targets and g3ar only
  cmake --build "$build" -j "$jobs" --target ${G3AR_SANITIZE_TARGETS}
  selection=(-R "^fuzz:")
elif ((${#suites[@]})); then
  targets=(g3ar_fuzzers g3ar_cli)
  for suite in "${suites[@]}"; do targets+=("g3ar_test_$suite"); done
  cmake --build "$build" -j "$jobs" --target "${targets[@]}"
  selection=(-R "^($(IFS='|'; echo "${suites[*]}")|fuzz):")
else
  cmake --build "$build" -j "$jobs"
  selection=()
fi
[[ -n "${G3AR_SANITIZE_BUILD_ONLY:-}" ]] && exit 0
# detect_leaks: LeakSanitizer too; UBSan prints the call's stack and stops at its first report.
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:halt_on_error=1:abort_on_error=1:strict_string_checks=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
# The install test builds an outside project against the installed (instrumented) libraries
# without the sanitizer flags: it is the release build's test (scripts/test.sh), not this one's.
# G3AR_SANITIZE_EXCLUDE: a regular expression of more tests to leave out (CI's slow ones).
exclude='^install: '
[[ -n "${G3AR_SANITIZE_EXCLUDE:-}" ]] && exclude+="|$G3AR_SANITIZE_EXCLUDE"
ctest --test-dir "$build" --output-on-failure -j "$jobs" -E "$exclude" "${selection[@]}" "$@"
