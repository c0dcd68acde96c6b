"""Markdown tables and matplotlib plots of the harness's rows (docs/results/README.md)."""
from pathlib import Path
from typing import Dict, List, Optional

from .._files import save_figure
from .harness import growth_exponent
from .variants import GROUP_LABELS, GROUP_TITLES, VARIANTS

STAGE_ORDER = ("images", "graph", "chunk", "infer", "merge")


def _duration(seconds: Optional[float]) -> str:
    if seconds is None:
        return "-"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, rest = divmod(int(round(seconds)), 60)
    return f"{minutes} min {rest:02d} s"


def _number(value, digits=3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _table(header: List[str], rows: List[List[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" if k == 0 else "---:" for k in range(len(header))) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def provenance_line(rows: List[Dict], label=lambda r: r.get("variant", "?")) -> str:
    """Which run each row comes from (date, machine, commit), all rows' at once when they share
    one; rows from before rows recorded it are named as such."""
    runs: Dict[tuple, List[str]] = {}
    for r in rows:
        key = (r.get("run_on"), r.get("machine"), r.get("commit"))
        runs.setdefault(key, []).append(label(r))
    parts = []
    for (date, machine, commit), labels in runs.items():
        what = (f"run {date} on {machine}" + (f", commit {commit}" if commit else "")) if date else \
            "no run date recorded (an earlier run, older than the provenance field)"
        parts.append(what + ("" if len(runs) == 1 else f": {', '.join(labels)}"))
    return ("Rows: " + "; ".join(parts) + ".\n") if parts else ""


def synthetic_tables(rows: List[Dict]) -> str:
    out = []
    cases = []
    for row in rows:
        if row["case"] not in cases:
            cases.append(row["case"])
    order = {variant.key: k for k, variant in enumerate(VARIANTS)}
    for case in cases:
        case_rows = sorted([r for r in rows if r["case"] == case], key=lambda r: order.get(r["key"], 99))
        budget = case_rows[0].get("budget", {})
        out.append(f"### {case}\n")
        preset = f"preset {case_rows[0]['preset']}; " if case_rows[0].get("preset") else ""
        out.append(f"{case_rows[0]['images']} images; {preset}chunk budget b_p = {budget.get('partition_budget')}, "
                   f"b_c = {budget.get('chunk_budget')}, window overlap {budget.get('overlap')} (baselines). "
                   "ATE and Chamfer-L1 in metres after Sim(3) alignment to the ground truth; times are the sum of "
                   "the stage times (a stage shared with the G3AR row counts its own time); peak memory is the "
                   "largest resident set of any stage. Registered partitions: planned chunks in the largest "
                   "component, of those that took part (rescue chunks, which predict again the images no chunk "
                   "registered or that were alone in their graph component, are counted apart). "
                   "\u2020: the reconstruction has several components (ATE over all of them, each aligned on its "
                   "own), not directly comparable with a full registration.\n")
        out.append(provenance_line(case_rows))
        resumed = [r for r in case_rows if r["ok"] and r["key"] in ("g3ar", "vggt_long", "merg3r")
                   and r.get("stage_reused", {}).get("chunk")]
        if resumed:
            out.append("These rows were rerun with `--resume`: the stages a row's own earlier run had computed "
                       "(up to the chunk plan) were reused and count with their recorded times."
                       + (" The classical backbone reads the features, which the earlier run had deleted, so its "
                          "inference time here includes extracting them again." if "classical" in case else "")
                       + "\n")
        groups = []
        for row in case_rows:
            for group in row["groups"]:
                if group not in groups:
                    groups.append(group)
        for group in groups:
            members = [r for r in case_rows if group in r["groups"]]
            table_rows = []
            for r in members:
                label = GROUP_LABELS.get(group, r["variant"]) if r["key"] == "g3ar" else r["variant"]
                if not r["ok"]:
                    table_rows.append([label, "failed: " + r["error"].replace("|", "/")[:120]] + ["-"] * 7)
                    continue
                partial = "\u2020" if r["components"] > 1 else ""
                rescue = f" (+{r['rescue_chunks']} rescue)" if r.get("rescue_chunks") else ""
                table_rows.append([label, f"{r['registered_partitions']}/{r['chunks']}{rescue}",
                                   f"{100 * r['coverage']:.1f}%", _number(r["ate_rmse"]) + partial, _number(r["ate_mean"]),
                                   _number(r["ate_median"]), _number(r["chamfer_l1"]), _duration(r["total_seconds"]),
                                   f"{r['peak_rss_gib']:.2f} GiB"])
            out.append(f"**{GROUP_TITLES[group]}**\n")
            out.append(_table(["Variant", "Registered partitions", "Coverage", "ATE RMSE", "ATE mean", "ATE median",
                               "Chamfer-L1", "Time", "Peak memory"], table_rows) + "\n")
            if group == "comparison":
                stage_rows = []
                for r in members:
                    if r["ok"]:
                        stage_rows.append([r["variant"]] + [_duration(r["stage_seconds"].get(s)) for s in STAGE_ORDER])
                out.append("Time per stage:\n")
                out.append(_table(["Variant"] + list(STAGE_ORDER), stage_rows) + "\n")
            if group == "global":
                out.append(_global_note(members))
    return "\n".join(out)


def _global_note(members: List[Dict]) -> str:
    """The global-optimisation table's note: what the bundle adjustment and the pose graph did and
    each row's merge time (the refinement runs inside the merge stage)."""
    notes = []
    for r in members:
        if not r["ok"]:
            continue
        if r.get("refinement"):
            b = r["refinement"]
            notes.append(f"Bundle adjustment: {b['rounds']} rounds over {b['points']:,} points and "
                         f"{b['observations']:,} observations, reprojection RMSE {b['initial_rmse_px']:.3f} -> "
                         f"{b['final_rmse_px']:.3f} px in {_duration(b['seconds'])}.")
        if r.get("pose_graph"):
            p = r["pose_graph"]
            notes.append(f"Pose graph: {p['edges']} alignments ({p['nodes']} chunks, {p['fixed_nodes']} fixed), "
                         f"cost {p['initial_cost']:.4g} -> {p['final_cost']:.4g} in {p['iterations']} iterations.")
    times = [f"{GROUP_LABELS['global'] if r['key'] == 'g3ar' else r['variant']} "
             f"{_duration(r['stage_seconds'].get('merge'))}" for r in members if r["ok"]]
    if times:
        notes.append("Merge time: " + "; ".join(times) + ".")
    return " ".join(notes) + "\n" if notes else ""


def scaling_table(rows: List[Dict]) -> str:
    failed = sorted([r for r in rows if not r["ok"]], key=lambda r: r["count"])
    rows = sorted([r for r in rows if r["ok"]], key=lambda r: r["count"])
    failures = "".join(f"\nFailed: {r['count']} images ({r['error']}).\n" for r in failed)
    if not rows:
        return "No scaling run succeeded.\n" + failures
    table_rows = [[str(r["count"])] + [_duration(r["stage_seconds"].get(s)) for s in STAGE_ORDER] +
                  [_duration(r["total_seconds"]), f"{1000 * r['total_seconds'] / r['count']:.0f} ms",
                   str(r["pairs_verified"]), f"{r['peak_rss_gib']:.2f} GiB", _number(r["ate_rmse"])] for r in rows]
    exponent = growth_exponent([r["count"] for r in rows], [r["total_seconds"] for r in rows])
    non_neural = growth_exponent([r["count"] for r in rows],
                                 [r["total_seconds"] - r["stage_seconds"].get("infer", 0) for r in rows])
    text = (f"Nested subsets of the '{rows[0]['scene']}' survey (the N images nearest its centre), preset "
            f"`{rows[0].get('preset')}`, backbone `{rows[0]['backbone']}`.\n\n")
    text += _table(["Images"] + list(STAGE_ORDER) + ["Total", "Per image", "Pairs verified", "Peak memory", "ATE RMSE"],
                   table_rows) + "\n\n"
    text += (f"Fitted growth exponent of total time against image count: **{_number(exponent, 2)}** "
             f"(without inference: {_number(non_neural, 2)}).\n")
    text += "\n" + provenance_line(rows + failed, label=lambda r: f"{r['count']} images")
    return text + failures


def real_table(rows: List[Dict]) -> str:
    out = []
    for name in sorted({r["dataset"] for r in rows}):
        members = [r for r in rows if r["dataset"] == name]
        g3ar = next((r for r in members if r["mapper"] == "g3ar"), None)
        table_rows = []
        for r in members:
            gps, ref = r.get("ate_vs_gps", {}), r.get("ate_vs_reference", {})
            versus = r.get("g3ar_ate_vs_this", {})
            method = r["method"] if r["mapper"] == "g3ar" else f"{r['method']} ({r['matching']} matching)"
            if not r["ok"]:
                table_rows.append([method, "failed: " + (r.get("error") or "")[:100]] + ["-"] * 6)
                continue
            ratio = "1.0x" if r["mapper"] == "g3ar" else (f"{r['runtime_ratio']:.1f}x" if r.get("runtime_ratio") else "-")
            table_rows.append([method, f"{r['registered']}/{r['images']}", _duration(r["total_seconds"]), ratio,
                               f"{_number(gps.get('rmse'), 2)} / {_number(gps.get('median'), 2)}",
                               f"{_number(ref.get('rmse'), 2)} / {_number(ref.get('median'), 2)}",
                               "-" if r["mapper"] == "g3ar" else _number(versus.get("rmse"), 2),
                               _stages(r)])
        out.append(f"### {name}\n")
        out.append("Runtime ratio = that method's time / g3ar's (same machine, same run). ATE in metres of camera "
                   "centres after a Sim(3) fit: against the EXIF GPS track (consumer GPS, metres of noise), "
                   "against the COLMAP 3.8 pseudo-reference of ../shared/data, and between g3ar's cameras and "
                   "that row's model (the model fitted onto g3ar's georeferenced cameras, RMSE in metres). The fit is least squares over every image both hold, so one camera placed "
                   "far off raises the RMSE and, through the fit, the median.\n")
        out.append(_table(["Method", "Registered", "Time", "Time / g3ar", "ATE vs GPS (RMSE / median)",
                           "ATE vs COLMAP 3.8 ref (RMSE / median)",
                           "g3ar ATE vs this model", "Stages"], table_rows) + "\n")
        if g3ar and g3ar["ok"]:
            out.append(f"g3ar peak memory {g3ar['peak_rss_gib']:.2f} GiB; {g3ar['components']} component(s).\n")
        out.append(provenance_line(members, label=lambda r: r["method"]))
    return "\n".join(out)


def _stages(row: Dict) -> str:
    return ", ".join(f"{k} {_duration(v)}" for k, v in row.get("stage_seconds", {}).items())


def plots(results: Path, synthetic: List[Dict], scaling: List[Dict], real: List[Dict]) -> List[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    comparison = [r for r in synthetic if "comparison" in r["groups"] and r["ok"] and r["ate_rmse"] is not None]
    if comparison:
        cases = list(dict.fromkeys(r["case"] for r in comparison))
        figure, axes = plt.subplots(1, 3, figsize=(14, 3.8))
        keys = [v.key for v in VARIANTS if "comparison" in v.groups]
        width = 0.8 / len(keys)
        for k, key in enumerate(keys):
            ates = [next((r["ate_relative"] * 100 for r in comparison if r["case"] == c and r["key"] == key), 0) for c in cases]
            times = [next((r["total_seconds"] for r in comparison if r["case"] == c and r["key"] == key), 0) for c in cases]
            coverage = [next((100 * r.get("largest_component_images", r["registered"]) / r["images"]
                              for r in comparison if r["case"] == c and r["key"] == key), 0) for c in cases]
            label = next(v.name for v in VARIANTS if v.key == key)
            axes[0].bar([i + k * width for i in range(len(cases))], ates, width, label=label)
            axes[1].bar([i + k * width for i in range(len(cases))], coverage, width, label=label)
            axes[2].bar([i + k * width for i in range(len(cases))], times, width, label=label)
        titles = ("ATE RMSE (% of the scene extent)", "in the largest component (% of images)", "time (s)")
        for axis, title in zip(axes, titles):
            axis.set_xticks([i + 0.4 - width / 2 for i in range(len(cases))])
            axis.set_xticklabels(cases, rotation=15, fontsize=8)
            axis.set_title(title, fontsize=10)
        axes[0].legend(fontsize=7)
        figure.tight_layout()
        save_figure(figure, results / "comparison.png", dpi=110)
        plt.close(figure)
        written.append("comparison.png")
    good = sorted([r for r in scaling if r["ok"]], key=lambda r: r["count"])
    if len(good) >= 2:
        figure, axis = plt.subplots(figsize=(5.5, 4))
        counts = [r["count"] for r in good]
        axis.loglog(counts, [r["total_seconds"] for r in good], "o-", label="total")
        for stage in ("graph", "infer", "merge"):
            axis.loglog(counts, [max(r["stage_seconds"].get(stage, 0), 1e-3) for r in good], ".--", label=stage)
        axis.set_xlabel("images")
        axis.set_ylabel("seconds")
        axis.legend(fontsize=8)
        axis.set_title("scaling", fontsize=10)
        figure.tight_layout()
        save_figure(figure, results / "scaling.png", dpi=110)
        plt.close(figure)
        written.append("scaling.png")
    runs = [r for r in real if r["ok"]]
    if runs:
        figure, axis = plt.subplots(figsize=(7, 3.5))
        labels = [r["method"] if r["mapper"] == "g3ar" else f"{r['method']}\n{r['matching']}" for r in runs]
        axis.bar(range(len(runs)), [r["total_seconds"] for r in runs], color=["C2" if r["mapper"] == "g3ar" else "C0" for r in runs])
        axis.set_xticks(range(len(runs)))
        axis.set_xticklabels(labels, fontsize=7)
        axis.set_ylabel("seconds")
        axis.set_title(f"{runs[0]['dataset']}: end-to-end time", fontsize=10)
        figure.tight_layout()
        save_figure(figure, results / "real.png", dpi=110)
        plt.close(figure)
        written.append("real.png")
    return written
