#!/usr/bin/env python3
"""Fault injection: `g3ar run` killed with SIGKILL at random moments, then run again, must end
with exports byte for byte those of an uninterrupted run (docs/reliability.md).

    .venv/bin/python scripts/fault_inject.py [--points 20] [--seed 1] [--work DIR]
        [--dataset DATASET] [--g3ar build/cpp/bin/g3ar] [-- extra g3ar run arguments]

Without --dataset it synthesizes the tiny survey; the run is single-threaded unless other
arguments are given (two uninterrupted multi-threaded runs differ in the last digits already). The uninterrupted run is timed first; each
point kills a fresh run at a moment drawn uniformly over that time (so the kills fall in the
graph, inference, merge and export stages in proportion to their length), reruns the same
command once to completion in the same workspace, and compares exports/colmap/*.txt,
exports/points.ply and exports/transforms.json with the uninterrupted run's. It also checks
that the killed run left no file under a real name that the rerun could not read, by the rerun
succeeding. Prints one line per point and exits 1 on any difference.
"""
import argparse
import filecmp
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXPORTS = ["colmap/cameras.txt", "colmap/images.txt", "colmap/points3D.txt", "points.ply", "transforms.json"]


def stage_of(log: str) -> str:
    """The stage the killed run was in, from the last stage its log finished."""
    running = "images"
    for marker, stage in [("] images:", "graph"), ("] proximity graph:", "chunk"), ("] infer:", "infer"),
                          ("] refine:", "merge"), ("] merge:", "export")]:
        if marker in log:
            running = stage
    return running


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--work", type=Path, help="working folder (default: a temporary one, removed after)")
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--g3ar", type=Path, default=ROOT / "build" / "cpp" / "bin" / "g3ar")
    parser.add_argument("extra", nargs="*", help="more `g3ar run` arguments (default: --preset fast --threads 1)")
    args = parser.parse_args()
    # One thread: the multi-threaded reductions (Ceres, the thread pool's sums) differ between
    # runs in the last digits, uninterrupted or not; one thread gives the same bytes every time.
    extra = args.extra or ["--preset", "fast", "--threads", "1"]
    work = args.work or Path(tempfile.mkdtemp(prefix="g3ar_fault_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        dataset = args.dataset
        if dataset is None:
            dataset = work / "tiny"
            if not (dataset / "images").exists():
                subprocess.run([str(args.g3ar), "synth", "--preset", "tiny", "--seed", "1", "--out", str(dataset)],
                               check=True, capture_output=True)
        command = lambda workspace: [str(args.g3ar), "run", str(dataset), "--workspace", str(workspace)] + extra

        reference = work / "reference"
        shutil.rmtree(reference, ignore_errors=True)
        start = time.perf_counter()
        done = subprocess.run(command(reference), capture_output=True, text=True)
        total = time.perf_counter() - start
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            return 1
        print(f"uninterrupted run: {total:.1f} s")
        rng = random.Random(args.seed)
        failures = 0
        for point in range(args.points):
            workspace = work / f"killed_{point:02d}"
            shutil.rmtree(workspace, ignore_errors=True)
            moment = rng.uniform(0.02, 0.98) * total
            with open(work / f"killed_{point:02d}.log", "w+") as log:
                process = subprocess.Popen(command(workspace), stdout=log, stderr=subprocess.STDOUT)
                try:
                    process.wait(timeout=moment)
                    killed = False  # it finished first (a faster moment of the machine)
                except subprocess.TimeoutExpired:
                    process.kill()  # SIGKILL: no handler runs, no file is closed properly
                    process.wait()
                    killed = True
                log.seek(0)
                reached = stage_of(log.read())
            rerun = subprocess.run(command(workspace), capture_output=True, text=True)
            differing = [name for name in EXPORTS
                         if rerun.returncode != 0 or not filecmp.cmp(reference / "exports" / name,
                                                                     workspace / "exports" / name, shallow=False)]
            ok = rerun.returncode == 0 and not differing
            failures += not ok
            print(f"point {point:2d}: {'killed' if killed else 'finished'} at {moment:5.1f} s ({reached}); "
                  f"rerun {'ok' if rerun.returncode == 0 else 'FAILED: ' + rerun.stderr.strip()[-300:]}; "
                  f"exports {'identical' if not differing else 'DIFFER: ' + ', '.join(differing)}")
            if ok:
                shutil.rmtree(workspace, ignore_errors=True)
        print(f"{args.points - failures} of {args.points} points resumed to identical exports")
        return 1 if failures else 0
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
