#!/usr/bin/env bash
# The main job: build g3ar, generate the `small` synthetic survey (three flights, 411 images, exact
# ground truth), reconstruct it with the classical backbone (no model weights) and print the
# summary: images registered, stage times and memory, ATE / Chamfer / coverage against the ground
# truth, and where the outputs are. Extra arguments go to `g3ar run` (e.g. --preset fast).
#   G3AR_DEMO_DIR   where the dataset and the workspace go (default: data/)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
bash scripts/build.sh
demo="${G3AR_DEMO_DIR:-$root/data}"
dataset="$demo/small"
if [[ ! -f "$dataset/gt/survey.json" ]]; then
  build/cpp/bin/g3ar synth --preset small --seed 1 --out "$dataset"
fi
build/cpp/bin/g3ar run "$dataset" --workspace "$demo/small-workspace" --backbone classical "$@"
