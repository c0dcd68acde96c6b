#!/usr/bin/env bash
# The main job (for now): build, then merge a generated multi-flight survey's chunks and print
# the pose errors of the three alignment topologies.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
bash scripts/build.sh
./build/cpp/examples/g3ar_merge_demo --out build/demo "$@"
