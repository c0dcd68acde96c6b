"""The three suites (synthetic, scaling, real) and their result rows."""
import json
import os
import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from .._files import write_text
from .colmap import run_colmap
from .runner import pipeline_options, run_g3ar
from .scenes import camera_centres, nested_subset, synthetic_dataset
from .variants import BY_KEY, VARIANTS


@dataclass
class Settings:
    quick: bool
    work: Path          # workspaces and rendered datasets
    results: Path       # tables, plots and raw rows
    shared_data: Path   # ../shared/data
    threads: Optional[int] = None
    keep_workspaces: bool = False
    resume: bool = False  # reuse the valid stages of existing workspaces (their recorded times)
    log: object = print


# (scene, backbone, groups) per mode. The quick cases shrink the chunk budget so that the 67-image
# tiny survey still has several chunks; the full cases use the paper's 75 / 95 / 35.
QUICK_BUDGET = {"chunking": {"partition_budget": 18, "chunk_budget": 26, "overlap": 10}}
ALL_GROUPS = ("comparison", "topology", "global", "candidates", "temporal_order")
SYNTHETIC_CASES = {
    True: [("tiny", "simulated:pi3", ALL_GROUPS), ("tiny", "classical", ("comparison", "topology", "global"))],
    False: [("small", "simulated:pi3", ALL_GROUPS), ("small", "classical", ALL_GROUPS),
            ("city", "simulated:pi3", ("comparison", "topology", "global")),
            ("large", "simulated:pi3", ("comparison",))],
}
# The quick cases take the fast preset (1,024 features at 1,200 px): with the paper preset the graph
# of each variant that builds its own took minutes of CI (the quick mode 30 of CI's minutes in
# all). The real suite's g3ar run keeps the paper preset, the default of `g3ar run`.
SYNTHETIC_PRESET = {True: "fast", False: "paper"}
SCALING = {True: ("tiny", [20, 40, 67]), False: ("large", [500, 1000, 2000, 5000])}
REAL = {True: "brighton_beach", False: "odm_seneca"}


def _save_rows(path: Path, rows: List[Dict], replace: Dict) -> List[Dict]:
    """Rows of `path`, with those matching every key of `replace` swapped for `rows`."""
    existing = json.loads(path.read_text()) if path.exists() else []
    kept = [row for row in existing if any(row.get(k) != v for k, v in replace.items())]
    merged = kept + rows
    write_text(path, json.dumps(merged, indent=1, default=float))
    return merged


def _row_from_run(run, **labels) -> Dict:
    metrics = run.metrics or {}
    ate = metrics.get("ate", {})
    row = dict(labels)
    row.update({
        "ok": run.ok, "error": run.error, "workspace": run.workspace, "images": run.images, "registered": run.registered,
        "coverage": metrics.get("coverage", run.registered / run.images if run.images else 0.0),
        "components": run.components, "chunks": run.partitions or run.chunks, "planned_chunks": run.chunks,
        "registered_partitions": run.largest_component_chunks, "rescue_chunks": run.rescue_chunks,
        "largest_component_images": run.largest_component_images,
        "ate_rmse": ate.get("rmse"), "ate_mean": ate.get("mean"), "ate_median": ate.get("median"),
        "ate_relative": metrics.get("ate_relative"), "rotation_error_deg": metrics.get("rotation_error_deg", {}).get("mean"),
        "chamfer_l1": metrics.get("chamfer", {}).get("chamfer_l1"), "extent": metrics.get("extent"),
        "cloud_beyond_2m": metrics.get("chamfer", {}).get("beyond_2m"),
        "stage_seconds": run.stage_seconds, "stage_reused": run.stage_reused, "total_seconds": run.total_seconds,
        "wall_seconds": run.wall_seconds, "peak_rss_gib": run.peak_rss_bytes / 2**30,
        "graph_edges": run.graph_edges, "pairs_verified": run.pairs_verified, "pose_graph": run.pose_graph,
        "refinement": run.refinement,
        "failed_alignments": run.failed_alignments,
    })
    row.update(provenance())
    return row


def provenance() -> Dict:
    """When, on what and from which source a row was run: the tables name it per case, since a
    suite rerun for some cases keeps the other cases' rows (``--scenes``, ``--variants``)."""
    machine = machine_description()
    return {"run_on": machine["date"][:10], "machine": f"{machine['cpu'] or '?'}, {machine['cores']} cores",
            "commit": source_commit()}


def source_commit() -> Optional[str]:
    """The checkout's short commit (``-dirty`` with uncommitted changes to tracked files other than
    docs/results/, which the harness itself rewrites as it goes), or None outside a git checkout."""
    import subprocess

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10)
        if commit.returncode != 0:
            return None
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", ".", ":(exclude)docs/results"], capture_output=True, timeout=30).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return None
    return commit.stdout.strip() + ("-dirty" if dirty else "")


def _drop_bulk(workspace: Path) -> None:
    for name in ("predictions", "features", "exports"):
        shutil.rmtree(workspace / name, ignore_errors=True)


def run_synthetic(settings: Settings, only_scenes=None, only_variants=None) -> List[Dict]:
    """Every case of SYNTHETIC_CASES (those of `only_scenes`, and of them only the variants of
    `only_variants`, when given); rows of the cases' other variants already in synthetic.json are
    kept."""
    rows_path = settings.results / "synthetic.json"
    rows = []
    if only_variants:
        unknown = sorted(set(only_variants) - set(BY_KEY))
        if unknown:
            raise ValueError(f"unknown variant(s) {unknown} ({', '.join(BY_KEY)})")
    for scene, backbone, groups in SYNTHETIC_CASES[settings.quick]:
        if only_scenes and scene not in only_scenes and f"{scene}/{backbone}" not in only_scenes:
            continue
        dataset = synthetic_dataset(scene, settings.work / "data", log=settings.log)
        case = f"{scene} / {backbone}"
        folder = case_folder(settings.work, scene, backbone)
        variants = [v for v in VARIANTS if set(v.groups) & set(groups) and (not only_variants or v.key in only_variants)]
        needed_by = {v.shares for v in variants if v.shares}
        case_rows = []
        for variant in variants:
            settings.log(f"[synthetic] {case}: {variant.name}")
            preset = SYNTHETIC_PRESET[settings.quick]
            options = pipeline_options(preset, backbone, variant.overrides, QUICK_BUDGET if settings.quick else None)
            shares = folder / variant.shares if variant.shares else None
            run = run_g3ar(dataset, folder / variant.key, options, gt=dataset / "gt", shares=shares,
                           threads=settings.threads, log=settings.log, resume=settings.resume)
            row = _row_from_run(run, suite="synthetic", case=case, scene=scene, backbone=backbone,
                                variant=variant.name, key=variant.key,
                                groups=[g for g in variant.groups if g in groups], note=variant.note,
                                budget=options["chunking"], preset=preset)
            case_rows.append(row)
            settings.log(f"  {_brief(row)}")
            rows = _save_rows(rows_path, [row], {"case": case, "key": variant.key})  # kept as it goes
            if not settings.keep_workspaces and variant.key not in needed_by:
                _drop_bulk(folder / variant.key)
        if not settings.keep_workspaces:
            for key in needed_by:
                _drop_bulk(folder / key)
    return rows


def case_folder(work: Path, scene: str, backbone: str) -> Path:
    return Path(work) / "synthetic" / f"{scene}-{backbone.replace(':', '-')}"


def _reread_real(rows: List[Dict], work: Path) -> List[Dict]:
    """The real suite's ATE columns again from the models its run left (g3ar's COLMAP export and
    each COLMAP model), against the data set's GPS track and reference."""
    for row in rows:
        folder = Path(work) / "real" / row["dataset"]
        g3ar_images = folder / "g3ar_colmap" / "images.txt"
        if not g3ar_images.exists():
            continue
        g3ar_centres = camera_centres(g3ar_images)
        if row["mapper"] == "g3ar":
            continue
        model = Path(row.get("model_folder") or folder / "colmap" / f"{row['matching']}_{row['mapper']}" / "largest_text")
        if (model / "images.txt").exists():
            row["g3ar_ate_vs_this"] = align_centres(camera_centres(model / "images.txt"), g3ar_centres)
            row["model_folder"] = str(model)
    return rows


def reread_rows(path: Path, work: Path, log=print, only_scenes=None) -> List[Dict]:
    """The rows of `path` rebuilt from their workspaces (no run), for a change in what is reported."""
    from .runner import G3arRun, read_workspace

    rows = json.loads(path.read_text()) if path.exists() else []
    if rows and rows[0].get("suite") == "real":
        rows = _reread_real(rows, work)
        write_text(path, json.dumps(rows, indent=1, default=float))
        log(f"re-read {len(rows)} rows of {path}")
        return rows
    out = []
    for row in rows:
        workspace = Path(row.get("workspace") or "")
        if not row.get("workspace") and row.get("suite") == "synthetic":
            workspace = case_folder(work, row["scene"], row["backbone"]) / row["key"]
        selected = not only_scenes or row.get("scene") in only_scenes or f"{row.get('scene')}/{row.get('backbone')}" in only_scenes
        if not row.get("ok") or not selected or not (workspace / "summary.json").exists():
            out.append(row)
            continue
        run = read_workspace(workspace, G3arRun(workspace=str(workspace), ok=True, wall_seconds=row.get("wall_seconds", 0)))
        labels = {k: row[k] for k in ("suite", "case", "scene", "backbone", "variant", "key", "groups", "note", "budget",
                                      "preset", "count", "dataset", "method", "matching", "mapper") if k in row}
        fresh = _row_from_run(run, **labels)
        fresh.update({k: v for k, v in row.items() if k not in fresh})
        out.append(fresh)
    write_text(path, json.dumps(out, indent=1, default=float))
    log(f"re-read {len(out)} rows of {path}")
    return out


def _brief(row: Dict) -> str:
    if not row["ok"]:
        return f"FAILED: {row['error']}"
    ate = "-" if row["ate_rmse"] is None else f"{row['ate_rmse']:.3f}"
    return (f"{row['registered']}/{row['images']} registered, {row['registered_partitions']}/{row['chunks']} partitions, "
            f"ATE {ate}, {row['total_seconds']:.1f} s, peak {row['peak_rss_gib']:.2f} GiB")


def run_scaling(settings: Settings, only_counts=None) -> List[Dict]:
    """The nested subsets of SCALING (only those of `only_counts` when given); rows of other counts
    already in scaling.json are kept."""
    scene, sizes = SCALING[settings.quick]
    if only_counts:
        unknown = sorted(set(only_counts) - set(sizes))
        if unknown:
            raise ValueError(f"no scaling run of {unknown} images (the suite has {sizes})")
        sizes = [count for count in sizes if count in only_counts]
    source = synthetic_dataset(scene, settings.work / "data", log=settings.log)
    rows = []
    for count in sizes:
        settings.log(f"[scaling] {count} images of '{scene}'")
        dataset = nested_subset(source, count, settings.work / "data" / f"{scene}-{count}")
        options = pipeline_options("fast", "simulated:pi3", {}, QUICK_BUDGET if settings.quick else None)
        workspace = settings.work / "scaling" / f"{scene}-{count}"
        run = run_g3ar(dataset, workspace, options, gt=dataset / "gt", threads=settings.threads, log=settings.log)
        row = _row_from_run(run, suite="scaling", scene=scene, backbone="simulated:pi3", preset="fast", count=count)
        settings.log(f"  {_brief(row)}")
        rows.append(row)
        _save_rows(settings.results / "scaling.json", [row], {"scene": scene, "count": count})
        if not settings.keep_workspaces:
            _drop_bulk(workspace)
    return rows


def growth_exponent(counts, seconds) -> Optional[float]:
    """Slope of log(seconds) against log(count), least squares."""
    points = [(c, s) for c, s in zip(counts, seconds) if c > 0 and s and s > 0]
    if len(points) < 2:
        return None
    x, y = np.log([p[0] for p in points]), np.log([p[1] for p in points])
    return float(np.polyfit(x, y, 1)[0])


def align_centres(estimate: Dict[str, np.ndarray], reference: Dict[str, np.ndarray]) -> Dict:
    """ATE of `estimate`'s camera centres against `reference`'s after a least-squares Sim(3)
    (Umeyama, equal weights) over the images both hold."""
    from .. import _core

    names = sorted(set(estimate) & set(reference))
    if len(names) < 3:
        return {"matched": len(names)}
    source = np.array([estimate[n] for n in names], dtype=float)
    target = np.array([reference[n] for n in names], dtype=float)
    sim3 = _core.solve_sim3_closed_form(source, target)
    rotation = np.asarray(sim3.rotation)
    aligned = sim3.scale * source @ rotation.T + np.asarray(sim3.translation)
    errors = np.linalg.norm(aligned - target, axis=1)
    extent = float(np.linalg.norm(target.max(axis=0) - target.min(axis=0)))
    return {"matched": len(names), "rmse": float(np.sqrt(np.mean(errors ** 2))), "mean": float(errors.mean()),
            "median": float(np.median(errors)), "max": float(errors.max()), "extent": extent}


def _gps_centres(dataset: Path) -> Dict[str, np.ndarray]:
    path = dataset / "colmap_reference" / "gps_enu_reference.txt"
    centres = {}
    if path.exists():
        for line in path.read_text().splitlines():
            fields = line.split()
            if len(fields) == 4 and not line.startswith("#"):
                centres[fields[0]] = np.array(list(map(float, fields[1:])))
    return centres


def run_real(settings: Settings) -> List[Dict]:
    name = REAL[settings.quick]
    dataset = settings.shared_data / name
    if not (dataset / "images").is_dir():
        raise FileNotFoundError(f"real data set {dataset} is missing (see ../shared/data/README.md)")
    folder = settings.work / "real" / name
    settings.log(f"[real] {name}: g3ar with the classical backbone")
    options = pipeline_options("paper", "classical", {})
    run = run_g3ar(dataset, folder / "g3ar", options, gt=dataset / "colmap_reference", threads=settings.threads,
                   log=settings.log)
    g3ar_row = _row_from_run(run, suite="real", dataset=name, method="g3ar (classical backbone)", matching="graph",
                             mapper="g3ar")
    settings.log(f"  {_brief(g3ar_row)}")
    g3ar_centres = {}
    if run.ok:
        _export_colmap_text(folder / "g3ar", folder / "g3ar_colmap")
        g3ar_centres = camera_centres(folder / "g3ar_colmap" / "images.txt")
    gps = _gps_centres(dataset)
    reference = camera_centres(dataset / "colmap_reference" / "images.txt")
    g3ar_row["ate_vs_gps"] = align_centres(g3ar_centres, gps)
    g3ar_row["ate_vs_reference"] = align_centres(g3ar_centres, reference)
    rows = [g3ar_row]
    settings.log(f"[real] {name}: COLMAP (pycolmap) incremental and global, spatial and sequential matching")
    colmap_runs = run_colmap(dataset, folder / "colmap", threads=settings.threads or -1, log=settings.log)
    for colmap in colmap_runs:
        centres = {k: np.asarray(v) for k, v in colmap.centres.items()}
        row = {"suite": "real", "dataset": name, "method": f"COLMAP {colmap.mapper}", "matching": colmap.matching,
               "mapper": colmap.mapper, "ok": colmap.ok, "error": colmap.error, "images": g3ar_row["images"],
               "registered": colmap.registered, "models": colmap.models, "stage_seconds": colmap.seconds,
               "total_seconds": colmap.total_seconds,
               "ate_vs_gps": align_centres(centres, gps), "ate_vs_reference": align_centres(centres, reference),
               # This model fitted onto g3ar's cameras (georeferenced: metres); COLMAP's own units
               # are arbitrary.
               "g3ar_ate_vs_this": align_centres(centres, g3ar_centres), "model_folder": colmap.model_folder,
               "runtime_ratio": colmap.total_seconds / g3ar_row["total_seconds"] if g3ar_row["total_seconds"] else None,
               **provenance()}
        rows.append(row)
        settings.log(f"  {colmap.matching} / {colmap.mapper}: {colmap.registered} registered, "
                     f"{colmap.total_seconds:.1f} s" + (f" (failed: {colmap.error})" if not colmap.ok else ""))
    if not settings.keep_workspaces:
        _drop_bulk(folder / "g3ar")
        for database in (folder / "colmap").glob("*.db"):
            database.unlink()
    return _save_rows(settings.results / "real.json", rows, {"dataset": name})


def _export_colmap_text(workspace: Path, out: Path) -> None:
    import subprocess
    import sys

    command = [os.environ["G3AR_BIN"]] if os.environ.get("G3AR_BIN") else [sys.executable, "-m", "g3ar"]
    subprocess.run(command + ["export", str(workspace), "--format", "colmap-text", "--out", str(out), "--quiet"],
                   check=True, capture_output=True)


def machine_description() -> Dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = 0
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                memory = int(line.split()[1]) * 1024
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": round(memory / 2**30, 1),
            "system": f"{platform.system()} {platform.release()}", "python": platform.python_version(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
