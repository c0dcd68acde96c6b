"""``python -m g3ar.evaluation [--quick] [--suites synthetic,scaling,real]``: runs the harness,
prints the tables and writes them with plots and raw rows to the results folder
(docs/results/, or docs/results/quick/ for --quick)."""
import argparse
import json
import os
import sys
import time
from pathlib import Path

from .._files import write_text
from .harness import REAL, SCALING, SYNTHETIC_CASES, Settings, machine_description, run_real, run_scaling, run_synthetic
from .tables import plots, real_table, scaling_table, synthetic_tables

SUITES = ("synthetic", "scaling", "real")


def _repository_root() -> Path:
    here = Path.cwd()
    for folder in [here] + list(here.parents):
        if (folder / "pyproject.toml").exists() and (folder / "libg3ar").is_dir():
            return folder
    return here


def write_report(results: Path, quick: bool, command: str) -> str:
    load = lambda name: json.loads((results / name).read_text()) if (results / name).exists() else []  # noqa: E731
    synthetic, scaling, real = load("synthetic.json"), load("scaling.json"), load("real.json")
    machine = json.loads((results / "machine.json").read_text()) if (results / "machine.json").exists() else {}
    figures = plots(results, synthetic, scaling, real)
    lines = [f"# Evaluation results{' (quick mode)' if quick else ''}\n",
             f"Written by `{command}` (python/g3ar/evaluation/). Machine: {machine.get('cpu', '?')}, "
             f"{machine.get('cores', '?')} cores, {machine.get('memory_gib', '?')} GiB, {machine.get('system', '')}; "
             f"last run {machine.get('date', '?')}. No GPU: the neural backbone is the simulated one (the "
             "survey's exact geometry with VGGT/Pi3/DA3-like noise), so the synthetic rows compare strategies, not "
             "networks. Raw rows: synthetic.json, scaling.json, real.json.\n"]
    if synthetic:
        lines.append("## Strategies and ablations on synthetic surveys\n")
        if "comparison.png" in figures:
            lines.append("![comparison](comparison.png)\n")
        lines.append(synthetic_tables(synthetic))
    if scaling:
        lines.append("## Scaling\n")
        if "scaling.png" in figures:
            lines.append("![scaling](scaling.png)\n")
        lines.append(scaling_table(scaling))
    if real:
        lines.append("## Real aerial data against COLMAP\n")
        if "real.png" in figures:
            lines.append("![real](real.png)\n")
        lines.append(real_table(real))
    text = "\n".join(lines)
    write_text(results / "README.md", text)
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m g3ar.evaluation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="the smallest cases (tiny survey, brighton_beach): CI")
    parser.add_argument("--suites", default=",".join(SUITES), help="comma-separated: synthetic, scaling, real")
    parser.add_argument("--scenes", default="", help="synthetic suite: only these scenes or scene/backbone cases (comma-separated)")
    parser.add_argument("--variants", default="",
                        help="synthetic suite: only these variants, by key (g3ar, vggt_long, merg3r, ...)")
    parser.add_argument("--counts", default="", help="scaling suite: only these image counts (comma-separated)")
    root = _repository_root()
    parser.add_argument("--results", type=Path, default=None, help="results folder (default docs/results[/quick])")
    parser.add_argument("--work", type=Path, default=None,
                        help="workspaces and rendered surveys (default $G3AR_EVAL_WORK or build/evaluation)")
    parser.add_argument("--shared-data", type=Path, default=root.parent / "shared" / "data")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads per run (default: all cores)")
    parser.add_argument("--keep-workspaces", action="store_true", help="keep predictions and features of every run")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the valid stages of existing workspaces (counted with their recorded times)")
    parser.add_argument("--reread", action="store_true",
                        help="rebuild the rows from their workspaces without running anything, then the report")
    parser.add_argument("--report-only", action="store_true", help="rewrite README.md and plots from the raw rows")
    args = parser.parse_args(argv)
    suites = [s for s in args.suites.split(",") if s]
    try:
        counts = [int(c) for c in args.counts.split(",") if c.strip()] or None
    except ValueError:
        parser.error(f"--counts takes whole numbers, not '{args.counts}'")
    unknown = [s for s in suites if s not in SUITES]
    if unknown:
        parser.error(f"unknown suite(s) {', '.join(unknown)} ({' | '.join(SUITES)})")
    results = args.results or root / "docs" / "results" / ("quick" if args.quick else "")
    work = args.work or Path(os.environ.get("G3AR_EVAL_WORK", root / "build" / "evaluation")) / (
        "quick" if args.quick else "full")
    results.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    def log(message):
        print(f"[{time.perf_counter() - started:7.1f} s] {message}", flush=True)

    command = "python -m g3ar.evaluation" + (" --quick" if args.quick else "")
    failures = []
    if args.reread:
        from .harness import reread_rows

        for name in ("synthetic.json", "scaling.json", "real.json"):
            if (results / name).exists():
                reread_rows(results / name, work, log=log, only_scenes=[s for s in args.scenes.split(',') if s] or None)
    elif not args.report_only:
        settings = Settings(quick=args.quick, work=work, results=results, shared_data=args.shared_data,
                            threads=args.threads, keep_workspaces=args.keep_workspaces, resume=args.resume,
                            log=log)
        write_text(results / "machine.json", json.dumps(machine_description(), indent=1))
        mode = "quick" if args.quick else "full"
        log(f"{mode} mode: synthetic {[c[:2] for c in SYNTHETIC_CASES[args.quick]]}, scaling {SCALING[args.quick]}, "
            f"real {REAL[args.quick]}; work folder {work}")
        for suite in suites:
            try:
                if suite == "synthetic":
                    run_synthetic(settings, [s for s in args.scenes.split(",") if s] or None,
                                  [v for v in args.variants.split(",") if v] or None)
                elif suite == "scaling":
                    run_scaling(settings, counts)
                else:
                    run_real(settings)
            except Exception as error:  # one suite failing does not lose the others' tables
                failures.append(f"{suite}: {type(error).__name__}: {error}")
                log(f"suite {suite} failed: {error}")
        if failures:
            print("\n".join(["evaluation: suites failed:"] + failures), file=sys.stderr)
    print(write_report(results, args.quick, command))
    log(f"tables written to {results / 'README.md'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
