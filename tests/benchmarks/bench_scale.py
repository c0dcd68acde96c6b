#!/usr/bin/env python3
"""The scale benchmark (docs/benchmarks.md, "Scale"): nested subsets of a synthetic survey (by
default `xlarge`, about 10,000 images, rendered once with `g3ar synth --preset xlarge --seed 1`),
each run end to end in a fresh workspace with the fast preset and the simulated Pi3 backbone, in
its own process. Per count: the non-neural stages' seconds per image (every stage but inference),
the stages' own times, peak resident memory, recall of the graph (pairs with >= 30% true overlap
both ways that are edges, judged by g3ar_bench_graph --graph), registered images and ATE; then the
growth exponent of the non-neural time (least squares of log seconds against log images).

    bench_scale.py --source DATASET --work DIR [--preset xlarge --seed 1] [--counts 1000 2000 5000 10000]
                   [--options fast] [--threads 2] [--bench-graph build/cpp/tests/benchmarks/g3ar_bench_graph]
                   [--json OUT]
"""
import argparse
import json
import pathlib
import re
import subprocess
import sys
import time

from g3ar.evaluation.harness import growth_exponent
from g3ar.evaluation.runner import pipeline_options, run_g3ar
from g3ar.evaluation.scenes import nested_subset

ROOT = pathlib.Path(__file__).resolve().parents[2]


def graph_recall(bench: pathlib.Path, dataset: pathlib.Path, workspace: pathlib.Path, preset: str, seed: int) -> dict:
    """g3ar_bench_graph's ground-truth judgement of the workspace's graph."""
    command = [str(bench), str(dataset), "--synthetic", preset, str(seed), "--graph", str(workspace / "graph")]
    start = time.perf_counter()
    process = subprocess.run(command, capture_output=True, text=True)
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {process.stderr.strip()[-400:]}")
    match = re.search(r"recall ([0-9.]+) of (\d+) pairs .*?; (\d+) of (\d+) edges", process.stdout)
    if not match:
        raise RuntimeError(f"no recall in the output of {' '.join(command)}:\n{process.stdout[-400:]}")
    return {"recall": float(match.group(1)), "positives": int(match.group(2)), "false_edges": int(match.group(3)),
            "edges": int(match.group(4)), "judge_seconds": time.perf_counter() - start}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", type=pathlib.Path, required=True, help="the rendered survey (g3ar synth --out)")
    parser.add_argument("--work", type=pathlib.Path, required=True)
    parser.add_argument("--preset", default="xlarge", help="the survey preset SOURCE was rendered from")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--counts", type=int, nargs="+", default=[1000, 2000, 5000, 10000])
    parser.add_argument("--options", default="fast", help="pipeline preset")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--bench-graph", type=pathlib.Path,
                        default=ROOT / "build" / "cpp" / "tests" / "benchmarks" / "g3ar_bench_graph")
    parser.add_argument("--json", type=pathlib.Path, help="write the rows here")
    args = parser.parse_args()
    if not (args.source / "images").is_dir() or not (args.source / "gt" / "images.txt").is_file():
        parser.error(f"{args.source} is not a rendered synthetic survey (images/ and gt/images.txt)")
    if not args.bench_graph.is_file():
        parser.error(f"{args.bench_graph} is missing (cmake --build build/cpp --target g3ar_bench_graph)")
    rows = []
    for count in sorted(args.counts):
        dataset = nested_subset(args.source, count, args.work / "data" / f"{args.preset}-{count}")
        workspace = args.work / "runs" / f"{args.preset}-{count}"
        options = pipeline_options(args.options, "simulated:pi3", {})
        print(f"[scale] {count} images: g3ar run ({args.options} preset, simulated:pi3)", flush=True)
        run = run_g3ar(dataset, workspace, options, gt=dataset / "gt", threads=args.threads)
        if not run.ok:
            print(f"  failed: {run.error}", flush=True)
            rows.append({"count": count, "ok": False, "error": run.error})
            continue
        stages = dict(run.stage_seconds)
        non_neural = sum(seconds for stage, seconds in stages.items() if stage != "infer")
        ate = (run.metrics or {}).get("ate", {})
        row = {"count": count, "ok": True, "images": run.images, "registered": run.registered,
               "components": run.components, "stage_seconds": stages, "non_neural_seconds": non_neural,
               "ms_per_image": 1000 * non_neural / count, "peak_rss_gib": run.peak_rss_bytes / 2**30,
               "ate_rmse": ate.get("rmse"), "pairs_verified": run.pairs_verified, "graph_edges": run.graph_edges}
        row.update(graph_recall(args.bench_graph, dataset, workspace, args.preset, args.seed))
        rows.append(row)
        stage_text = ", ".join(f"{stage} {seconds:.1f}" for stage, seconds in stages.items())
        ate_text = "-" if row["ate_rmse"] is None else f"{row['ate_rmse']:.3f} m"
        print(f"  {row['registered']}/{count} registered, {row['components']} component(s); non-neural "
              f"{non_neural:.1f} s = {row['ms_per_image']:.1f} ms/image ({stage_text}); peak {row['peak_rss_gib']:.2f} GiB; "
              f"recall {row['recall']:.3f} of {row['positives']}, {row['false_edges']} false of {row['edges']} edges; "
              f"{row['pairs_verified']} pairs verified; ATE {ate_text}", flush=True)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=2))
    ok = [row for row in rows if row.get("ok")]
    exponent = growth_exponent([row["count"] for row in ok], [row["non_neural_seconds"] for row in ok])
    graph = growth_exponent([row["count"] for row in ok], [row["stage_seconds"].get("graph", 0) for row in ok])
    if exponent is not None:
        print(f"growth exponent (non-neural seconds against images, {len(ok)} counts): {exponent:.3f}; "
              f"graph stage alone {graph:.3f}")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "growth_exponent": exponent, "graph_growth_exponent": graph},
                                        indent=2))
    return 0 if len(ok) == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
