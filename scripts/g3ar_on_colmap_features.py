#!/usr/bin/env python3
"""g3ar on COLMAP 4's own SIFT features: what g3ar makes of the keypoints the COLMAP reference
was built from (the converse of scripts/colmap_on_g3ar_features.py).

    .venv/bin/python scripts/g3ar_on_colmap_features.py DATASET WORKSPACE [--preset paper]
        [--max-image-size 2000] [--max-features 4096] [--options OPTIONS.json] [--gt GT]

COLMAP (pycolmap, CPU) extracts SIFT as the evaluation's COLMAP runs do
(python/g3ar/evaluation/colmap.py: longer side at most 2,000, 4,096 features, which COLMAP's rule,
whole scale levels from the coarsest, exceeds by the last level it takes). Its keypoints, moved
to g3ar's pixel convention (first pixel centre at (0, 0); COLMAP's is at (0.5, 0.5)), and its
RootSIFT descriptors (uint8, x 512, as COLMAP stores them; made unit rows again) go into
WORKSPACE's feature store with FeatureStore.put, under the key of the preset's SIFT matcher, and
`g3ar run` then uses them for every stage: retrieval, the graph, the chunks, the refinement.
COLMAP's extraction is ~15x slower than g3ar's (7.5 s against 0.5 s for an 1,800 x 1,350 photo
on one core), so this is a measurement, not a mode. docs/evaluation.md has the figures.
Needs pycolmap (scripts/setup.sh --full installs it).
"""
import argparse
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import g3ar


def colmap_features(dataset: Path, database: Path, max_image_size: int, max_features: int):
    """COLMAP's SIFT for every image of the dataset, in a COLMAP database."""
    import pycolmap

    names = [str(p.relative_to(dataset / "images")) for p in sorted((dataset / "images").rglob("*")) if p.is_file()]
    if database.exists():
        database.unlink()
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = max_image_size
    extraction.sift.max_num_features = max_features
    pycolmap.extract_features(database, dataset / "images", image_names=names, extraction_options=extraction,
                              device=pycolmap.Device.cpu)


def put_colmap_features(database: Path, images, store) -> int:
    """Every image's COLMAP keypoints and descriptors into a g3ar feature store; the keypoints."""
    connection = sqlite3.connect(database)
    ids = {name: image_id for image_id, name in connection.execute("SELECT image_id, name FROM images")}
    sizes = {camera_id: (width, height) for camera_id, width, height in
             connection.execute("SELECT camera_id, width, height FROM cameras")}
    cameras = dict(connection.execute("SELECT image_id, camera_id FROM images"))
    total = 0
    for image_id in range(len(images)):
        name = images.image(image_id).name
        if name not in ids:
            raise RuntimeError(f"COLMAP extracted no features from {name}")
        rows, columns, blob = connection.execute("SELECT rows, cols, data FROM keypoints WHERE image_id = ?",
                                                 (ids[name],)).fetchone()
        keypoints = np.frombuffer(blob, np.float32).reshape(rows, columns)
        drows, dcolumns, dblob = connection.execute("SELECT rows, cols, data FROM descriptors WHERE image_id = ?",
                                                    (ids[name],)).fetchone()
        descriptors = np.frombuffer(dblob, np.uint8).reshape(drows, dcolumns).astype(np.float32)
        descriptors /= np.maximum(np.linalg.norm(descriptors, axis=1, keepdims=True), 1e-12)
        # Columns x, y and the affine shape a11 a12 a21 a22 (6) or scale and orientation (4).
        sigma = (np.sqrt(np.abs(keypoints[:, 2] * keypoints[:, 5] - keypoints[:, 3] * keypoints[:, 4]))
                 if columns == 6 else keypoints[:, 2])
        features = g3ar.ImageFeatures()
        features.width, features.height = sizes[cameras[ids[name]]]
        features.keypoints = np.ascontiguousarray(keypoints[:, :2] - 0.5)
        features.scales = 2.0 * sigma  # a diameter, as OpenCV's keypoint size
        features.descriptors = descriptors
        store.put(images, image_id, features)
        total += rows
    connection.close()
    return total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", type=Path)
    parser.add_argument("workspace", type=Path)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--max-image-size", type=int, default=2000)
    parser.add_argument("--max-features", type=int, default=4096)
    parser.add_argument("--options", type=Path, help="options JSON for `g3ar run` (its `features` name the store's key)")
    parser.add_argument("--gt", type=Path, help="ground truth or COLMAP reference for the evaluation")
    args = parser.parse_args()
    if args.workspace.exists():
        sys.exit(f"{args.workspace} exists; give a new workspace")
    options = g3ar.PipelineOptions.preset_options(args.preset)
    if args.options:
        options = g3ar.PipelineOptions.from_json(args.options.read_text(), options)
    matcher = g3ar.SiftMatcher(options.features)
    images = g3ar.ImageCollection.from_dataset(args.dataset)
    args.workspace.mkdir(parents=True)
    store = g3ar.FeatureStore(args.workspace / "features", matcher)
    database = args.workspace / "colmap_features.db"
    start = time.perf_counter()
    colmap_features(args.dataset, database, args.max_image_size, args.max_features)
    seconds = time.perf_counter() - start
    keypoints = put_colmap_features(database, images, store)
    print(f"COLMAP SIFT: {keypoints} keypoints in {len(images)} images ({keypoints / len(images):.0f} per image), "
          f"{seconds:.1f} s; stored as {matcher.key}")
    command = [sys.executable, "-m", "g3ar", "run", str(args.dataset), "--workspace", str(args.workspace),
               "--preset", args.preset]
    if args.options:
        command += ["--options", str(args.options)]
    if args.gt:
        command += ["--gt", str(args.gt)]
    return subprocess.run(command).returncode


if __name__ == "__main__":
    sys.exit(main())
