"""The evaluation harness's parts: option overrides, stage sharing, nested subsets, ATE of
camera centres, the growth exponent, the tables; and one variant pair run end to end on tiny."""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

import g3ar
from g3ar import _files as g3ar_files
from g3ar.evaluation import harness, runner, scenes, tables
from g3ar.evaluation.variants import BY_KEY, VARIANTS


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    dataset = tmp_path_factory.mktemp("tiny")
    g3ar.synth.make_scene("tiny", seed=1, out=dataset)
    return dataset


def test_every_variant_gives_valid_options_and_shares_an_existing_variant():
    for variant in VARIANTS:
        options = runner.pipeline_options("paper", "simulated:pi3", variant.overrides, harness.QUICK_BUDGET)
        assert options["backbone"]["spec"] == "simulated:pi3"
        assert options["chunking"]["chunk_budget"] == 26
        assert variant.shares is None or variant.shares in BY_KEY
    assert runner.pipeline_options("paper", "classical", BY_KEY["vggt_long"].overrides)["chunking"]["method"] == "sequential"
    assert runner.pipeline_options("paper", "classical", BY_KEY["g3ar_lm"].overrides)["merge"]["assembler"]["pose_graph"]["enabled"]
    with pytest.raises(ValueError, match="chunking.methd"):
        runner.pipeline_options("paper", "classical", {"chunking": {"methd": "sequential"}})
    with pytest.raises(ValueError, match="unknown chunking method 'random'"):
        runner.pipeline_options("paper", "classical", {"chunking": {"method": "random"}})


def test_linked_workspaces_share_files_without_changing_the_source(tmp_path):
    source = tmp_path / "a"
    (source / "graph").mkdir(parents=True)
    (source / "graph" / "graph.g3g").write_bytes(b"graph")
    (source / "features" / "sift").mkdir(parents=True)
    (source / "features" / "sift" / "x.g3f").write_bytes(b"features")
    (source / "eval").mkdir()
    (source / "eval" / "metrics.json").write_text("{}")
    (source / "merge").mkdir()
    (source / "merge" / "merge.json").write_text("{}")
    target = tmp_path / "b"
    runner.link_workspace(source, target)
    assert os.path.samefile(source / "graph" / "graph.g3g", target / "graph" / "graph.g3g")
    assert os.path.samefile(source / "features" / "sift" / "x.g3f", target / "features" / "sift" / "x.g3f")
    assert not (target / "eval").exists()  # results of the source run are not carried over
    assert not (target / "merge").exists()  # every variant merges on its own
    # g3ar replaces a file by renaming a new one into place: the source keeps its content.
    replacement = target / "graph" / "graph.g3g.partial"
    replacement.write_bytes(b"new graph")
    os.replace(replacement, target / "graph" / "graph.g3g")
    assert (source / "graph" / "graph.g3g").read_bytes() == b"graph"


def test_a_cached_survey_is_reused_only_with_the_current_ground_truth(tiny, tmp_path, monkeypatch):
    recorded = json.loads((tiny / "gt" / "survey.json").read_text())
    assert recorded["ground_truth_version"] == g3ar.GROUND_TRUTH_VERSION
    renders = []
    monkeypatch.setattr(scenes.subprocess, "run", lambda command, check: renders.append(command))
    folder = tmp_path / "tiny"
    (folder / "gt").mkdir(parents=True)
    (folder / "gt" / "survey.json").write_text(json.dumps(recorded))
    assert scenes.synthetic_dataset("tiny", tmp_path, log=lambda _: None) == folder and renders == []
    # Rendered before the version existed (points.ply without the margin): removed, rendered again.
    del recorded["ground_truth_version"]
    (folder / "gt" / "survey.json").write_text(json.dumps(recorded))
    (folder / "images").mkdir()
    messages = []
    assert scenes.synthetic_dataset("tiny", tmp_path, log=messages.append) == folder
    assert len(renders) == 1 and renders[0][renders[0].index("--out") + 1] == str(folder)
    assert not folder.exists()  # the stand-in renderer wrote nothing; the old files are gone
    assert "ground truth version 1" in messages[0]
    (folder / "gt").mkdir(parents=True)
    (folder / "gt" / "survey.json").write_text(json.dumps({"preset": "small", "seed": 1}))
    with pytest.raises(RuntimeError, match="holds another survey"):
        scenes.synthetic_dataset("tiny", tmp_path)


def test_nested_subsets_are_nested_and_filter_every_file(tiny, tmp_path):
    small = scenes.nested_subset(tiny, 20, tmp_path / "s20")
    large = scenes.nested_subset(tiny, 40, tmp_path / "s40")
    names = lambda folder: {str(p.relative_to(folder / "images")) for p in (folder / "images").rglob("*.jpg")}  # noqa: E731
    assert len(names(small)) == 20 and len(names(large)) == 40
    assert names(small) <= names(large)
    rows = (small / "metadata.csv").read_text().strip().splitlines()
    assert len(rows) == 21 and rows[0].startswith("file,")
    assert set(scenes.camera_centres(small / "gt" / "images.txt")) == names(small)
    assert json.loads((small / "gt" / "survey.json").read_text())["preset"] == "tiny"
    collection = g3ar.ImageCollection.from_dataset(str(small))
    assert collection.num_images == 20
    with pytest.raises(ValueError, match="fewer than 500"):
        scenes.nested_subset(tiny, 500, tmp_path / "s500")


def test_ate_of_centres_recovers_a_similarity_and_reports_noise(rng):
    reference = {f"i{k}": rng.normal(scale=50, size=3) for k in range(30)}
    scale, angle = 0.37, 0.6
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    estimate = {k: (rotation @ v) * scale + np.array([3.0, -2.0, 7.0]) for k, v in reference.items()}
    exact = harness.align_centres(estimate, reference)
    assert exact["matched"] == 30 and exact["rmse"] < 1e-9
    noisy = {k: v + rng.normal(scale=0.1 * scale, size=3) for k, v in estimate.items()}
    noisy["only_here"] = np.zeros(3)
    result = harness.align_centres(noisy, reference)
    assert result["matched"] == 30
    assert 0.08 < result["rmse"] < 0.25  # 0.1 m per axis of noise, in reference units
    assert harness.align_centres({"a": np.zeros(3)}, reference) == {"matched": 0}


def test_growth_exponent_of_a_power_law():
    counts = [500, 1000, 2000, 5000]
    assert harness.growth_exponent(counts, [3e-3 * c ** 1.3 for c in counts]) == pytest.approx(1.3, abs=1e-9)
    assert harness.growth_exponent([10], [1.0]) is None


def test_tables_mark_partial_registrations_and_failures():
    base = {"case": "tiny / simulated:pi3", "images": 67, "budget": {"partition_budget": 18, "chunk_budget": 26,
                                                                      "overlap": 10}}
    def row(key, **fields):
        variant = BY_KEY[key]
        out = dict(base, key=key, variant=variant.name, groups=list(variant.groups), ok=True, error="",
                   registered=67, coverage=1.0, components=1, chunks=4, registered_partitions=4, ate_rmse=0.5,
                   ate_mean=0.4, ate_median=0.3, chamfer_l1=1.0, total_seconds=20.0, peak_rss_gib=0.5,
                   stage_seconds={"graph": 15.0, "infer": 4.0, "merge": 1.0}, pose_graph=None)
        out.update(fields)
        return out
    text = tables.synthetic_tables([row("g3ar", registered_partitions=3), row("edges_temporal", registered_partitions=2, components=2),
                                    row("vggt_long", ok=False, error="chunk 3 | failed")])
    assert "| Temporal edges only | 2/4 | 100.0% | 0.500\u2020 |" in text
    assert "| VGGT-Long style (sequential chunks, chain) | failed: chunk 3 / failed |" in text
    assert "| Temporal + retrieval + propagation edges | 3/4 | 100.0% | 0.500 |" in text  # relabelled; one component


def test_each_case_names_the_run_its_rows_come_from():
    base = {"case": "small / simulated:pi3", "images": 411, "budget": {}, "ok": True, "error": "", "registered": 411,
            "coverage": 1.0, "components": 1, "chunks": 6, "registered_partitions": 6, "ate_rmse": 0.05,
            "ate_mean": 0.04, "ate_median": 0.03, "chamfer_l1": 3.0, "total_seconds": 200.0, "peak_rss_gib": 1.0,
            "stage_seconds": {}, "pose_graph": None}
    fresh = {"run_on": "2026-12-22", "machine": "AMD EPYC, 2 cores", "commit": "6630b02"}
    def row(key, **fields):
        variant = BY_KEY[key]
        return dict(base, key=key, variant=variant.name, groups=list(variant.groups), **fields)
    text = tables.synthetic_tables([row("g3ar", **fresh), row("vggt_long", **fresh)])
    assert "Rows: run 2026-12-22 on AMD EPYC, 2 cores, commit 6630b02.\n" in text  # one run: no names
    text = tables.synthetic_tables([row("g3ar", **fresh), row("vggt_long")])
    assert ("Rows: run 2026-12-22 on AMD EPYC, 2 cores, commit 6630b02: G3AR (graph chunks + MST); no run date "
            "recorded (an earlier run, older than the provenance field): VGGT-Long style (sequential chunks, chain).") in text
    recorded = harness.provenance()
    assert len(recorded["run_on"]) == 10 and recorded["machine"].endswith("cores")
    assert recorded["commit"] is None or len(recorded["commit"]) >= 7


def test_the_global_table_sets_the_bundle_adjustment_against_the_merge_alone_and_the_pose_graph():
    base = {"case": "small / simulated:pi3", "images": 411, "preset": "paper",
            "budget": {"partition_budget": 75, "chunk_budget": 95, "overlap": 35}}
    def row(key, merge_seconds, **fields):
        variant = BY_KEY[key]
        out = dict(base, key=key, variant=variant.name, groups=list(variant.groups), ok=True, error="",
                   registered=411, coverage=1.0, components=1, chunks=6, registered_partitions=6, ate_rmse=1.2,
                   ate_mean=1.1, ate_median=1.0, chamfer_l1=3.8, total_seconds=180.0, peak_rss_gib=1.1,
                   stage_seconds={"graph": 140.0, "infer": 27.0, "merge": merge_seconds}, pose_graph=None,
                   refinement=None)
        out.update(fields)
        return out
    refinement = {"rounds": 2, "points": 41234, "observations": 170000, "initial_rmse_px": 3.5, "final_rmse_px": 0.41,
                  "seconds": 75.0}
    pose_graph = {"edges": 9, "nodes": 6, "fixed_nodes": 1, "initial_cost": 0.5, "final_cost": 0.01, "iterations": 4}
    text = tables.synthetic_tables([row("g3ar", 90.0, ate_rmse=0.3, refinement=refinement),
                                    row("g3ar_merge_only", 14.0), row("g3ar_lm", 15.5, pose_graph=pose_graph)])
    assert "411 images; preset paper; chunk budget b_p = 75, b_c = 95" in text
    section = text[text.index("**Global optimisation**"):]
    assert "| G3AR + bundle adjustment (the global refinement, on by default) | 6/6 | 100.0% | 0.300 |" in section
    assert "| G3AR without the global refinement (the merge alone) | 6/6 | 100.0% | 1.200 |" in section
    assert "Bundle adjustment: 2 rounds over 41,234 points and 170,000 observations, reprojection RMSE 3.500 -> " \
           "0.410 px in 1 min 15 s." in section
    assert "Pose graph: 9 alignments (6 chunks, 1 fixed), cost 0.5 -> 0.01 in 4 iterations." in section
    assert "Merge time: G3AR + bundle adjustment (the global refinement, on by default) 1 min 30 s; G3AR without " \
           "the global refinement (the merge alone) 14.0 s; G3AR + Levenberg-Marquardt (pose graph) 15.5 s." in section
    # The ablations without bundle adjustment turn the refinement off; the default keeps it.
    assert BY_KEY["g3ar_merge_only"].overrides["merge"]["refine"]["mode"] == "none"
    assert BY_KEY["g3ar_lm"].overrides["merge"]["refine"]["mode"] == "none"
    assert runner.pipeline_options("paper", "simulated:pi3", {})["merge"]["refine"]["mode"] == "ba"


def test_a_baseline_and_g3ar_run_end_to_end_on_tiny(tiny, tmp_path):
    # The fast preset (as the C++ pipeline tests): the paper preset's 4,096-feature graph alone
    # took minutes of CI here, and the harness's plumbing is the same.
    g3ar_options = runner.pipeline_options("fast", "simulated:pi3", {}, harness.QUICK_BUDGET)
    full = runner.run_g3ar(tiny, tmp_path / "g3ar", g3ar_options, gt=tiny / "gt")
    assert full.ok, full.error
    assert full.registered == 67 and full.chunks >= 4 and full.pairs_verified > 0
    assert full.metrics["ate"]["rmse"] < 1.0
    chain = runner.pipeline_options("fast", "simulated:pi3", BY_KEY["topology_temporal"].overrides, harness.QUICK_BUDGET)
    shared = runner.run_g3ar(tiny, tmp_path / "chain", chain, gt=tiny / "gt", shares=tmp_path / "g3ar")
    assert shared.ok, shared.error
    assert shared.stage_reused["graph"] and shared.stage_reused["infer"] and not shared.stage_reused["merge"]
    assert shared.stage_seconds["graph"] == pytest.approx(full.stage_seconds["graph"])
    # The refinement is on by default and reported; the merge-alone ablation has none.
    assert full.refinement["rounds"] >= 1 and full.refinement["points"] > 0
    assert full.refinement["final_rmse_px"] < full.refinement["initial_rmse_px"]
    alone = runner.pipeline_options("fast", "simulated:pi3", BY_KEY["g3ar_merge_only"].overrides, harness.QUICK_BUDGET)
    merge_only = runner.run_g3ar(tiny, tmp_path / "merge_only", alone, gt=tiny / "gt", shares=tmp_path / "g3ar")
    assert merge_only.ok and merge_only.refinement is None and merge_only.registered == 67
    bad = runner.run_g3ar(tiny, tmp_path / "bad", dict(g3ar_options, backbone={"spec": "torchscript:/nonexistent.pt"}))
    assert not bad.ok and bad.error


def test_a_rerun_of_some_variants_or_counts_replaces_only_their_rows(tmp_path):
    path = tmp_path / "rows.json"
    harness._save_rows(path, [{"case": "a", "key": "g3ar", "v": 1}, {"case": "a", "key": "merg3r", "v": 1},
                              {"case": "b", "key": "g3ar", "v": 1}], {"case": "a"})
    harness._save_rows(path, [{"case": "a", "key": "g3ar", "v": 2}], {"case": "a", "key": "g3ar"})
    rows = json.loads(path.read_text())
    assert sorted((r["case"], r["key"], r["v"]) for r in rows) == [("a", "g3ar", 2), ("a", "merg3r", 1), ("b", "g3ar", 1)]
    settings = harness.Settings(quick=True, work=tmp_path / "work", results=tmp_path, shared_data=tmp_path)
    with pytest.raises(ValueError, match="unknown variant"):
        harness.run_synthetic(settings, None, ["g3ar", "nope"])
    with pytest.raises(ValueError, match="no scaling run of \\[12345\\]"):
        harness.run_scaling(settings, [20, 12345])
    assert not (tmp_path / "work").exists()  # refused before anything was rendered


def test_the_harness_writes_its_results_whole_or_not_at_all(tmp_path):
    """The results (rows, tables, plots, subsets) go through g3ar's atomic writer: on a full disk
    the old rows stay as they were, the error says 'disk full', and no temporary file is left."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        path = disk / "results" / "rows.json"
        harness._save_rows(path, [{"case": "a", "key": "g3ar", "v": 1}], {"case": "a"})
        before = path.read_bytes()
        with pytest.raises(RuntimeError, match="disk full"):
            harness._save_rows(path, [{"case": "b", "key": "g3ar", "note": "x" * (1 << 20)}], {"case": "b"})
        assert path.read_bytes() == before
        assert sorted(p.name for p in path.parent.iterdir()) == ["rows.json"]
        with pytest.raises(RuntimeError, match="disk full"):
            g3ar_files.write_text(disk / "README.md", "y" * (1 << 20))
        assert not (disk / "README.md").exists()
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_copied_file_keeps_its_bytes_and_time(tmp_path):
    source = tmp_path / "a.bin"
    source.write_bytes(bytes(range(256)) * 3)
    os.utime(source, ns=(1_500_000_000_000_000_000, 1_600_000_000_000_000_000))
    copied = g3ar_files.copy_file(source, tmp_path / "deep" / "b.bin")
    assert copied.read_bytes() == source.read_bytes()
    assert copied.stat().st_mtime_ns == source.stat().st_mtime_ns
    with pytest.raises(FileNotFoundError):
        g3ar_files.copy_file(tmp_path / "missing.bin", tmp_path / "c.bin")
    assert not (tmp_path / "c.bin").exists()
