#!/usr/bin/env bash
# Runs the libFuzzer targets of tests/fuzz (docs/reliability.md, "Fuzzing"), two at a time
# (one per core by default), each with AddressSanitizer + UBSan, on its seed corpus
# (tests/fuzz/make_seeds.py, from a real run of the sanitized g3ar) and what earlier runs found.
#   bash scripts/fuzz.sh [SECONDS] [TARGET...]     # each target for SECONDS (default 60)
#   bash scripts/fuzz.sh --runs N [TARGET...]      # each target for N executions
# Targets: prediction features graph plan reconstruction colmap_text colmap_binary ply las
# manifest_csv options_json exif workspace_records, and torch_contract when the TorchScript
# backbone is built (default: all built). Prints one line per target
# (executions, executions per second, coverage) and exits 1 if any target found a crash, a leak,
# a sanitizer report or a timeout; the input is in build/fuzz/artifacts/, the log in
# build/fuzz/logs/. A finding becomes a regression test: put the input under
# tests/fuzz/regressions/TARGET/ (ctest of scripts/sanitize.sh replays it) and fix the reader.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
limit=(-max_total_time=60)
if [[ "${1:-}" == "--runs" ]]; then
  limit=(-runs="$2")
  shift 2
elif [[ "${1:-}" =~ ^[0-9]+$ ]]; then
  limit=(-max_total_time="$1")
  shift
fi
targets=("$@")
build="${G3AR_SANITIZE_BUILD:-build/sanitize}"
G3AR_SANITIZE_BUILD_ONLY=1 G3AR_SANITIZE_BUILD="$build" G3AR_SANITIZE_TARGETS="g3ar_fuzzers g3ar_cli" \
  bash scripts/sanitize.sh
if ((${#targets[@]} == 0)); then  # every target built (torch_contract with the TorchScript backbone)
  for binary in "$build"/fuzz/g3ar_fuzz_*; do targets+=("${binary##*/g3ar_fuzz_}"); done
fi
out="$root/build/fuzz"
mkdir -p "$out/logs" "$out/artifacts" "$out/corpus"
if [[ ! -d "$out/seeds" ]]; then
  echo "fuzz: writing the seed corpus ($out/seeds) from a run of the sanitized g3ar"
  ASAN_OPTIONS=detect_leaks=1 .venv/bin/python tests/fuzz/make_seeds.py --g3ar "$build/bin/g3ar" --out "$out/seeds.tmp"
  mv "$out/seeds.tmp" "$out/seeds"
fi
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"

fuzz_one() {
  local target="$1"
  shift
  mkdir -p "$out/corpus/$target"
  local inputs=()  # what exists of the seeds and the regressions (torch_contract has no seeds)
  [[ -d $out/seeds/$target ]] && inputs+=("$out/seeds/$target")
  [[ -d tests/fuzz/regressions/$target ]] && inputs+=(tests/fuzz/regressions/$target)
  # New inputs go to corpus/TARGET (the first folder); the seeds and regressions are only read.
  # -rss_limit_mb: a reader that believes a size field and allocates gigabytes is a finding.
  "$build/fuzz/g3ar_fuzz_$target" "$@" -rss_limit_mb=2048 -timeout=20 -max_len=65536 -print_final_stats=1 \
    -artifact_prefix="$out/artifacts/$target-" "$out/corpus/$target" "${inputs[@]}" \
    > "$out/logs/$target.log" 2>&1
}
export -f fuzz_one
export build out

jobs="${G3AR_FUZZ_JOBS:-$(nproc)}"
start=$(date +%s)
printf '%s\n' "${targets[@]}" | xargs -P "$jobs" -I{} bash -c 'fuzz_one "$1" "${@:2}" || true' _ {} "${limit[@]}"

failed=0
for target in "${targets[@]}"; do
  log="$out/logs/$target.log"
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -1 || true)
  if grep -qE '^==[0-9]+==ERROR|^SUMMARY: |runtime error:|fuzz: a reader let|Test unit written to' "$log"; then
    echo "fuzz: $target: FOUND A PROBLEM after ${runs:-?} executions (log: $log)"
    grep -E '^==[0-9]+==ERROR|^SUMMARY: |runtime error:|fuzz: a reader let|Test unit written to' "$log" | head -5 | sed 's/^/  /'
    failed=1
  elif [[ -z "$runs" ]]; then
    echo "fuzz: $target: did not run (log: $log)"
    tail -5 "$log" | sed 's/^/  /'
    failed=1
  else
    echo "fuzz: $target: ${runs} executions, ${speed}/s, ${cov:-cov: ?}, no finding"
  fi
done
echo "fuzz: ${#targets[@]} targets in $(( $(date +%s) - start )) s"
exit "$failed"
