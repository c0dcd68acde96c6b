#!/usr/bin/env bash
# The evaluation harness (python/g3ar/evaluation/, results in docs/results/): strategies and
# ablations on synthetic surveys, scaling, and g3ar against COLMAP (pycolmap) on real aerial photos.
#   scripts/evaluate.sh --quick        the smallest cases (what CI runs), into docs/results/quick/
#   scripts/evaluate.sh                everything (hours on two cores), into docs/results/
#   scripts/evaluate.sh --suites real  one suite; --help lists the options
# Needs the build (scripts/build.sh) and the package in .venv (scripts/test.sh installs it).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export G3AR_BIN="${G3AR_BIN:-$root/build/cpp/bin/g3ar}"
[[ -x "$G3AR_BIN" ]] || { echo "evaluate: build first (scripts/build.sh)" >&2; exit 2; }
cd "$root"
exec "$root/.venv/bin/python" -m g3ar.evaluation "$@"
