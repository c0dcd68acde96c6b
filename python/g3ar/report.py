"""``g3ar report WS``: one HTML page (WS/report/index.html) with the workspace's figures.

Figures (matplotlib, also saved as PNG beside the page): camera positions by flight, the
proximity graph's edges coloured by kind, the chunk partition, the chunk graph's spanning tree,
the per-edge alignment residuals, the stage timings; and the evaluation metrics when
WS/eval/metrics.json exists (``g3ar eval`` or ``g3ar run`` with ground truth writes it).

Positions are the registered camera centres (x, y of the largest component's frame: local ENU
metres when georeferenced); images the merge did not place are left out of the position plots.
"""
import argparse
import base64
import csv
import html
import json
import logging
import sys
from pathlib import Path

from . import _core
from ._files import save_figure, write_text

EDGE_COLOURS = {"temporal": "#1f77b4", "retrieval": "#d62728", "propagation": "#2ca02c", "reconnection": "#9467bd"}


def _load_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None


class WorkspaceData:
    """What the figures need, read from a workspace folder."""

    def __init__(self, workspace: Path):
        self.root = Path(workspace)
        if not (self.root / "workspace.json").exists():
            raise ValueError(f"{self.root} is not a g3ar workspace (no workspace.json)")
        self.settings = json.loads((self.root / "workspace.json").read_text())
        manifest = self.root / "images" / "manifest.csv"
        self.images = list(csv.DictReader(manifest.open())) if manifest.exists() else []
        self.flights = {}
        for image_id, row in enumerate(self.images):
            self.flights.setdefault(row.get("sequence", "0"), []).append(image_id)
        graph_folder = self.root / "graph"
        self.graph = _core.load_graph_build_result(graph_folder).graph if (graph_folder / "graph.g3g").exists() else None
        plan_path = self.root / "chunks" / "plan.g3c"
        self.plan = _core.ChunkPlan.load(plan_path) if plan_path.exists() else None
        model_path = self.root / "merge" / "reconstruction.g3r"
        self.reconstruction = _core.Reconstruction.load(model_path) if model_path.exists() else None
        self.merge = _load_json(self.root / "merge" / "merge.json")
        self.metrics = _load_json(self.root / "eval" / "metrics.json")
        self.stages = {}
        for stage, folder in [("images", "images"), ("graph", "graph"), ("chunk", "chunks"),
                              ("infer", "predictions"), ("merge", "merge")]:
            record = _load_json(self.root / folder / "stage.json")
            if record:
                self.stages[stage] = record
        self.positions = {}  # image id -> (x, y), largest component only
        if self.reconstruction is not None and self.reconstruction.num_images:
            sizes = [c.num_images for c in self.reconstruction.components]
            largest = max(range(len(sizes)), key=sizes.__getitem__)
            centres = self.reconstruction.projection_centers()
            for row, image in enumerate(self.reconstruction.images):
                if image.component == largest:
                    self.positions[image.image_id] = (centres[row, 0], centres[row, 1])


def _new_axes(plt, title):
    figure, axes = plt.subplots(figsize=(7, 6), dpi=110)
    axes.set_title(title)
    return figure, axes


def _positions_figure(plt, data: WorkspaceData):
    figure, axes = _new_axes(plt, "Camera positions by flight")
    for flight, ids in sorted(data.flights.items()):
        points = [data.positions[i] for i in ids if i in data.positions]
        if points:
            xs, ys = zip(*points)
            axes.plot(xs, ys, "-o", markersize=3, linewidth=0.6, label=f"flight {flight} ({len(points)}/{len(ids)})")
    axes.set_aspect("equal", adjustable="datalim")
    axes.legend(fontsize=8)
    return figure


def _graph_figure(plt, data: WorkspaceData):
    figure, axes = _new_axes(plt, "Proximity graph edges by kind")
    counts = {}
    for edge in data.graph.edges:
        a, b = data.positions.get(edge.image_id1), data.positions.get(edge.image_id2)
        if a is None or b is None:
            continue
        kind = edge.kind.label
        counts[kind] = counts.get(kind, 0) + 1
        axes.plot([a[0], b[0]], [a[1], b[1]], color=EDGE_COLOURS.get(kind, "grey"), linewidth=0.4, alpha=0.6)
    for kind, count in counts.items():
        axes.plot([], [], color=EDGE_COLOURS.get(kind, "grey"), label=f"{kind} ({count})")
    if data.positions:
        xs, ys = zip(*data.positions.values())
        axes.scatter(xs, ys, s=4, color="black", zorder=3)
    axes.set_aspect("equal", adjustable="datalim")
    axes.legend(fontsize=8)
    return figure


def _chunk_centres(data: WorkspaceData):
    centres = {}
    for chunk in data.plan.chunks:
        points = [data.positions[i] for i in chunk.core_images if i in data.positions]
        if points:
            xs, ys = zip(*points)
            centres[chunk.chunk_id] = (sum(xs) / len(xs), sum(ys) / len(ys))
    return centres


def _partition_figure(plt, data: WorkspaceData):
    figure, axes = _new_axes(plt, f"Chunk partition ({len(data.plan.chunks)} chunks, core images)")
    colours = plt.get_cmap("tab20")
    for chunk in data.plan.chunks:
        points = [data.positions[i] for i in chunk.core_images if i in data.positions]
        if points:
            xs, ys = zip(*points)
            axes.scatter(xs, ys, s=10, color=colours(chunk.chunk_id % 20))
    for chunk_id, (x, y) in _chunk_centres(data).items():
        axes.annotate(str(chunk_id), (x, y), fontsize=8, ha="center", weight="bold")
    axes.set_aspect("equal", adjustable="datalim")
    return figure


def _tree_figure(plt, data: WorkspaceData):
    figure, axes = _new_axes(plt, "Chunk graph: spanning tree (green aligned, red failed)")
    centres = _chunk_centres(data)
    tree = set()
    for alignment in data.merge["alignments"]:
        a, b = centres.get(alignment["parent_chunk"]), centres.get(alignment["child_chunk"])
        tree.add(frozenset((alignment["parent_chunk"], alignment["child_chunk"])))
        if a is None or b is None:
            continue
        ok = alignment["status"] == "aligned"
        axes.plot([a[0], b[0]], [a[1], b[1]], color="#2ca02c" if ok else "#d62728", linewidth=2.5)
    # The other chunk-graph edges: chunks sharing images.
    members = {chunk.chunk_id: set(chunk.members) for chunk in data.plan.chunks}
    ids = sorted(members)
    for i, k in enumerate(ids):
        for l in ids[i + 1:]:
            if frozenset((k, l)) in tree or not (members[k] & members[l]):
                continue
            a, b = centres.get(k), centres.get(l)
            if a is not None and b is not None:
                axes.plot([a[0], b[0]], [a[1], b[1]], color="lightgrey", linewidth=0.8, zorder=0)
    references = {component["reference_chunk"] for component in data.merge["components"]}
    for chunk_id, (x, y) in centres.items():
        axes.scatter([x], [y], s=120 if chunk_id in references else 50,
                     color="gold" if chunk_id in references else "white", edgecolor="black", zorder=3)
        axes.annotate(str(chunk_id), (x, y), fontsize=7, ha="center", va="center", zorder=4)
    axes.set_aspect("equal", adjustable="datalim")
    return figure


def _residuals_figure(plt, data: WorkspaceData):
    figure, axes = plt.subplots(figsize=(8, 4), dpi=110)
    alignments = data.merge["alignments"]
    axes.set_title("Alignment residual per tree edge (median residual / point spread)")
    labels = [f'{a["child_chunk"]}->{a["parent_chunk"]}' for a in alignments]
    values = [max(a["relative_residual"], 0.0) for a in alignments]
    colours = ["#2ca02c" if a["status"] == "aligned" else "#d62728" for a in alignments]
    axes.bar(range(len(values)), values, color=colours)
    axes.set_xticks(range(len(values)))
    axes.set_xticklabels(labels, rotation=90, fontsize=6)
    axes.set_ylabel("relative residual")
    return figure


def _timings_figure(plt, data: WorkspaceData):
    figure, axes = plt.subplots(figsize=(7, 3.5), dpi=110)
    names = list(data.stages)
    seconds = [data.stages[name]["seconds"] for name in names]
    memory = [data.stages[name]["peak_rss_bytes"] / 2**20 for name in names]
    axes.barh(names, seconds, color="#1f77b4")
    for row, (value, mib) in enumerate(zip(seconds, memory)):
        axes.annotate(f" {value:.1f} s, {mib:.0f} MiB", (value, row), va="center", fontsize=8)
    axes.set_xlabel("seconds (peak memory beside)")
    axes.set_title("Stage timings")
    axes.invert_yaxis()
    return figure


def write_report(workspace, out=None) -> Path:
    """Writes the report of ``workspace`` (default WS/report/index.html) and returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = WorkspaceData(Path(workspace))
    out = Path(out) if out else data.root / "report" / "index.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    figures = []
    builders = [("positions", "Camera positions by flight", _positions_figure, bool(data.positions)),
                ("graph", "Proximity graph", _graph_figure, data.graph is not None and bool(data.positions)),
                ("partition", "Chunk partition", _partition_figure, data.plan is not None and bool(data.positions)),
                ("tree", "Spanning tree", _tree_figure, data.plan is not None and data.merge is not None),
                ("residuals", "Alignment residuals", _residuals_figure,
                 data.merge is not None and bool(data.merge["alignments"])),
                ("timings", "Stage timings", _timings_figure, bool(data.stages))]
    for name, title, build, available in builders:
        if not available:
            continue
        figure = build(plt, data)
        figure.tight_layout()
        png = out.parent / f"{name}.png"
        figures.append((title, save_figure(figure, png)))  # as every file g3ar writes: whole or not at all
        plt.close(figure)

    rows = [("dataset", data.settings.get("dataset", "")),
            ("backbone", data.settings.get("options", {}).get("backbone", {}).get("spec", "")),
            ("preset", data.settings.get("options", {}).get("preset", "")),
            ("images", len(data.images))]
    if data.merge:
        rows += [("registered", f'{data.merge["registered"]} of {data.merge["num_images"]}'),
                 ("components", len(data.merge["components"])),
                 ("points", data.merge["points"]),
                 ("missing chunks", ", ".join(map(str, data.merge["missing_chunks"])) or "none"),
                 ("failed alignments", sum(a["status"] != "aligned" for a in data.merge["alignments"]))]
    if data.metrics:
        m = data.metrics
        rows += [("coverage", f'{100 * m["coverage"]:.1f}% ({m["num_registered"]} of {m["num_reference"]})'),
                 ("ATE RMSE", f'{m["ate"]["rmse"]:.4g} ({100 * m.get("ate_relative", 0):.3f}% of the '
                              f'{m.get("extent", 0):.4g} extent)'),
                 ("rotation error mean / max (deg)",
                  f'{m["rotation_error_deg"]["mean"]:.3f} / {m["rotation_error_deg"]["max"]:.3f}')]
        if "chamfer" in m:
            rows.append(("Chamfer-L1", f'{m["chamfer"]["chamfer_l1"]:.4g}'))
    table = "\n".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows)
    body = "\n".join(
        f'<h2>{html.escape(title)}</h2>\n<img alt="{html.escape(title)}" src="data:image/png;base64,'
        f'{base64.b64encode(png).decode()}">' for title, png in figures)
    write_text(out, f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>g3ar report: {html.escape(str(data.root))}</title>
<style>body {{ font-family: sans-serif; max-width: 1000px; margin: 2em auto; }}
th {{ text-align: left; padding-right: 2em; }} img {{ max-width: 100%; }}</style></head>
<body><h1>g3ar report</h1>
<table>{table}</table>
{body}
</body></html>
""")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="g3ar report", description=__doc__.splitlines()[0])
    parser.add_argument("workspace")
    parser.add_argument("--out", help="HTML file to write (default WS/report/index.html)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug messages")
    args = parser.parse_args(argv)
    if args.quiet or args.verbose:
        logging.getLogger("g3ar").setLevel(logging.WARNING if args.quiet else logging.DEBUG)
    try:
        path = write_report(args.workspace, args.out)
    except (ValueError, OSError) as error:
        print(f"g3ar report: error: {error}", file=sys.stderr)
        return 1
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
