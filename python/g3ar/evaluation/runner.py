"""Running g3ar once, in its own process and workspace, and reading back what it measured."""
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

from .._files import copy_file, write_text
STAGES = ("images", "graph", "chunk", "infer", "merge")
_STAGE_FOLDERS = {"images": "images", "graph": "graph", "chunk": "chunks", "infer": "predictions", "merge": "merge"}


def _merge_dicts(base: Dict, overrides: Dict) -> Dict:
    out = dict(base)
    for key, value in overrides.items():
        out[key] = _merge_dicts(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def pipeline_options(preset: str, backbone: str, overrides: Dict, extra: Optional[Dict] = None) -> Dict:
    """The full PipelineOptions JSON of a preset with the backbone and the overrides applied."""
    from .. import _core

    options = json.loads(_core.PipelineOptions.preset_options(preset).to_json())
    options["backbone"]["spec"] = backbone
    options = _merge_dicts(options, overrides)
    if extra:
        options = _merge_dicts(options, extra)
    _core.PipelineOptions.from_json(json.dumps(options))  # checked: unknown keys and bad values raise
    return options


def link_workspace(source: Path, target: Path) -> None:
    """Starts `target` from `source`'s features and stage results, as hard links (g3ar replaces
    files by renaming new ones into place, so the source is never changed through a link)."""
    # Not the merge: every variant merges on its own (its merge options or inputs differ).
    for name in ["features"] + [folder for stage, folder in _STAGE_FOLDERS.items() if stage != "merge"]:
        folder = source / name
        if not folder.is_dir():
            continue
        for path in folder.rglob("*"):
            if path.is_file():
                destination = target / path.relative_to(source)
                destination.parent.mkdir(parents=True, exist_ok=True)
                if not destination.exists():
                    try:
                        os.link(path, destination)
                    except OSError:  # another file system
                        copy_file(path, destination)


@dataclass
class G3arRun:
    """What one `g3ar run` measured (times are the stage records': a stage reused from a shared
    workspace counts with the time it took where it was computed)."""
    workspace: str
    ok: bool
    error: str = ""
    wall_seconds: float = 0.0              # this process, reused stages loaded not recomputed
    stage_seconds: Dict[str, float] = field(default_factory=dict)
    stage_reused: Dict[str, bool] = field(default_factory=dict)
    peak_rss_bytes: int = 0                # max over the stage records (so over shared stages too)
    images: int = 0
    registered: int = 0
    components: int = 0
    chunks: int = 0
    partitions: int = 0                    # planned chunks that took part in the merge
    largest_component_chunks: int = 0      # of those, in the largest component ("registered partitions")
    rescue_chunks: int = 0
    largest_component_images: int = 0
    failed_alignments: int = 0
    graph_edges: int = 0
    pairs_verified: int = 0
    metrics: Dict = field(default_factory=dict)  # eval/metrics.json
    pose_graph: Optional[Dict] = None
    refinement: Optional[Dict] = None      # merge.json's global refinement, in brief (None when off)

    @property
    def total_seconds(self) -> float:
        return sum(self.stage_seconds.values())

    def todict(self) -> Dict:
        out = dict(self.__dict__)
        out["total_seconds"] = self.total_seconds
        return out


def _g3ar_command() -> List[str]:
    native = os.environ.get("G3AR_BIN")
    return [native] if native else [sys.executable, "-m", "g3ar"]


def run_g3ar(dataset: Path, workspace: Path, options: Dict, gt: Optional[Path] = None,
             shares: Optional[Path] = None, threads: Optional[int] = None, log=None, resume: bool = False) -> G3arRun:
    """`g3ar run DATASET --workspace WS --options FILE [--gt GT] --no-export` in a fresh process,
    in a fresh workspace (`resume`: in the existing one, whose valid stages are reused with their
    recorded times)."""
    workspace = Path(workspace)
    if workspace.exists() and not resume:
        shutil.rmtree(workspace)
    workspace.mkdir(parents=True, exist_ok=True)
    if shares is not None and Path(shares).is_dir():
        link_workspace(Path(shares), workspace)
    options_file = workspace.parent / f"{workspace.name}.options.json"
    write_text(options_file, json.dumps(options, indent=2))
    command = _g3ar_command() + ["run", str(dataset), "--workspace", str(workspace), "--options", str(options_file),
                                 "--no-export", "--quiet"]
    if gt is not None:
        command += ["--gt", str(gt)]
    if threads:
        command += ["--threads", str(threads)]
    start = time.perf_counter()
    process = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - start
    write_text(workspace.parent / f"{workspace.name}.log", process.stdout + process.stderr)
    result = G3arRun(workspace=str(workspace), ok=process.returncode == 0, wall_seconds=wall)
    if not result.ok:
        lines = [line for line in (process.stderr or process.stdout).strip().splitlines() if line.strip()]
        result.error = lines[-1] if lines else f"exit code {process.returncode}"
        if log:
            log(f"  failed: {result.error}")
        return result
    return read_workspace(workspace, result)


def read_workspace(workspace: Path, result: G3arRun) -> G3arRun:
    summary = json.loads((workspace / "summary.json").read_text())
    for stage in summary["stages"]:
        name = stage["stage"]
        result.stage_seconds[name] = float(stage.get("recorded_seconds", stage["seconds"]))
        result.stage_reused[name] = bool(stage["reused"])
    peak = int(summary.get("peak_rss_bytes", 0))
    for name, folder in _STAGE_FOLDERS.items():
        record = workspace / folder / "stage.json"
        if record.exists():
            peak = max(peak, int(json.loads(record.read_text()).get("peak_rss_bytes", 0)))
    result.peak_rss_bytes = peak
    result.images = summary["images"]
    result.registered = summary["registered"]
    result.components = summary["components"]
    result.chunks = summary["chunks"]
    result.failed_alignments = summary.get("failed_alignments", 0)
    result.graph_edges = summary.get("graph_edges", 0)
    merge_report = workspace / "merge" / "merge.json"
    if merge_report.exists():
        merge = json.loads(merge_report.read_text())
        # Partitions are the planned chunks (rescue chunks, ids after the plan's, count apart); a
        # planned chunk whose only image moved to a rescue chunk takes no part.
        planned = [[c for c in component["chunks"] if c < result.chunks] for component in merge["components"]]
        taking_part = {c for chunks in planned for c in chunks} | {c for c in merge["missing_chunks"] if c < result.chunks}
        result.partitions = len(taking_part)
        result.largest_component_chunks = max((len(chunks) for chunks in planned), default=0)
        result.rescue_chunks = len(merge.get("rescue_chunks", []))
        result.largest_component_images = max((c["num_images"] for c in merge["components"]), default=0)
        result.pose_graph = merge.get("pose_graph")
        refinement = merge.get("refinement")
        if refinement and refinement.get("rounds"):
            result.refinement = {key: refinement.get(key) for key in (
                "seconds", "initial_rmse_px", "final_rmse_px", "points", "observations", "message")}
            result.refinement["rounds"] = len(refinement["rounds"])
    metrics = workspace / "eval" / "metrics.json"
    if metrics.exists():
        result.metrics = json.loads(metrics.read_text())
    result.pairs_verified = _pairs_verified(workspace)
    return result


def _pairs_verified(workspace: Path) -> int:
    graph_file = workspace / "graph" / "graph.g3g"
    if not graph_file.exists():
        return 0
    from .. import _core

    try:
        return len(_core.load_graph_build_result(str(workspace / "graph")).attempts)
    except (AttributeError, RuntimeError, ValueError):
        return 0
