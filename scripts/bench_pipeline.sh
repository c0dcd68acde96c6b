#!/usr/bin/env bash
# End-to-end benchmarks of the pipeline (figures in docs/benchmarks.md), each in a fresh workspace:
#   seneca  ../shared/data/odm_seneca (167 real photos) with the classical backbone, evaluated
#           against COLMAP's model in colmap_reference/ (whose TIME_SECONDS is COLMAP's time)
#   large   the `large` synthetic preset (5,560 images) with the simulated backbone: peak memory
#           and the time per image of the stages that are not the (simulated) network
#   tiny    the `tiny` preset with the classical backbone (a quick check)
#   seneca-colmap  seneca, then COLMAP 4.x (pycolmap, CPU) on the same photos right after it:
#           SIFT, spatial matching and the incremental mapper, as docs/results' real suite runs
#           them; prints both times and their ratio (about 10 more minutes on two cores)
# usage: scripts/bench_pipeline.sh seneca|seneca-colmap|large|tiny [WORKDIR] [g3ar run options...]
# Prints g3ar's summary, then /usr/bin/time's wall time and peak memory, then per-image figures.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case="${1:?usage: bench_pipeline.sh seneca|seneca-colmap|large|tiny [WORKDIR] [g3ar run options...]}"
work="${2:-${TMPDIR:-/tmp}/g3ar_bench_pipeline}"
shift $(( $# >= 2 ? 2 : 1 ))
g3ar="${G3AR_BIN:-$root/build/cpp/bin/g3ar}"  # G3AR_BIN: another build of the command
python="$root/.venv/bin/python"
[[ -x "$g3ar" ]] || { echo "bench_pipeline: build first (scripts/build.sh)" >&2; exit 2; }
mkdir -p "$work"
colmap=false
if [[ "$case" == seneca-colmap ]]; then case=seneca; colmap=true; fi
workspace="$work/$case-workspace"
rm -rf "$workspace"
case "$case" in
  seneca)
    dataset="$root/../shared/data/odm_seneca"
    set -- --backbone classical --gt "$dataset/colmap_reference" "$@"
    echo "COLMAP on the same photos (colmap_reference/TIME_SECONDS): $(cat "$dataset/colmap_reference/TIME_SECONDS") s"
    ;;
  large|tiny)
    dataset="$work/$case"
    if [[ ! -f "$dataset/gt/survey.json" ]]; then
      "$g3ar" synth --preset "$case" --seed 1 --out "$dataset"
    fi
    if [[ "$case" == large ]]; then set -- --backbone simulated:pi3 "$@"; else set -- --backbone classical "$@"; fi
    ;;
  *) echo "bench_pipeline: unknown case '$case' (seneca | seneca-colmap | large | tiny)" >&2; exit 2 ;;
esac
/usr/bin/time -v "$g3ar" run "$dataset" --workspace "$workspace" "$@" 2> "$work/$case.time" | tee "$work/$case.out"
grep -E "Elapsed \(wall clock\)|Maximum resident set size" "$work/$case.time"
"$python" - "$workspace/summary.json" <<'EOF'
import json, sys
summary = json.load(open(sys.argv[1]))
stages = {s["stage"]: s["seconds"] for s in summary["stages"]}
n = summary["images"]
cpu_stages = sum(seconds for stage, seconds in stages.items() if stage != "infer")
print(f"per image: all stages {1000 * sum(stages.values()) / n:.1f} ms, without inference {1000 * cpu_stages / n:.1f} ms"
      f" ({', '.join(f'{k} {1000 * v / n:.1f}' for k, v in stages.items())}); peak RSS {summary['peak_rss_bytes'] / 2**30:.2f} GiB")
EOF
if $colmap; then
  "$python" - "$dataset" "$work/colmap" "$workspace/summary.json" <<'EOF'
import json, sys
from pathlib import Path
from g3ar.evaluation.colmap import run_colmap
dataset, work, summary = Path(sys.argv[1]), Path(sys.argv[2]), json.load(open(sys.argv[3]))
g3ar_seconds = sum(s["seconds"] for s in summary["stages"])
(run,) = run_colmap(dataset, work, matchings=("spatial",), mappers=("incremental",),
                    log=lambda line: print(line, flush=True))
if not run.ok:
    sys.exit(f"COLMAP failed: {run.error}")
stages = ", ".join(f"{k} {v:.1f} s" for k, v in run.seconds.items())
print(f"COLMAP incremental (spatial matching): {run.registered} registered, {run.total_seconds:.1f} s ({stages})")
print(f"g3ar {g3ar_seconds:.1f} s: {run.total_seconds / g3ar_seconds:.2f}x faster than COLMAP incremental in this run")
EOF
fi
