#!/usr/bin/env python3
"""COLMAP 4 (pycolmap) on g3ar's own features: how far the COLMAP pseudo-reference can judge g3ar.

    .venv/bin/python scripts/colmap_on_g3ar_features.py WORKSPACE DATASET OUT [--matches spatial|tracks]
        [--reference DATASET/colmap_reference]

WORKSPACE is a finished `g3ar run` workspace (its features/ and exports/colmap); DATASET the
folder with images/. The database gets g3ar's keypoints and descriptors (RootSIFT as COLMAP stores
SIFT: x 512, uint8) instead of COLMAP's extraction; then
  --matches spatial  COLMAP's spatial matching (15 GPS neighbours, 150 m) and verification,
  --matches tracks   the pairs of g3ar's final tracks (exports/colmap) as verified matches,
then COLMAP's incremental mapper. Prints the model and, with --reference, the ATE of camera
centres against it after a Sim(3) fit (the evaluation's alignment). Needs pycolmap
(scripts/setup.sh --full installs it). docs/evaluation.md, "The COLMAP pseudo-reference", has the figures.
"""
import argparse
import collections
import itertools
import shutil
import struct
import sys
import time
from pathlib import Path

import numpy as np


def read_features(path: Path):
    """A g3ar feature file (features/feature_store.cc): width, height, keypoints (first pixel
    centre at (0, 0)), descriptors."""
    data = path.read_bytes()
    if data[:8] != b"G3ARFEAT":
        raise ValueError(f"{path}: not a g3ar feature file")
    offset = 24  # magic, version, payload size, CRC
    _, _, width, height, dim = struct.unpack_from("<QqiiQ", data, offset)
    offset += 32
    arrays = []
    for columns, dtype in ((2, np.float32), (1, np.float32), (dim, np.float32)):
        (count,) = struct.unpack_from("<Q", data, offset)
        offset += 8
        arrays.append(np.frombuffer(data, dtype, count, offset).reshape(-1, columns))
        offset += 4 * count
    keypoints, _, descriptors = arrays
    return width, height, keypoints, descriptors


def read_centres(images_txt: Path):
    """Camera centres by image name from a COLMAP images.txt."""
    centres = {}
    lines = [line for line in images_txt.read_text().splitlines() if not line.startswith("#")]
    for line in lines[::2]:
        fields = line.split()
        if len(fields) < 10:
            continue
        qw, qx, qy, qz, tx, ty, tz = map(float, fields[1:8])
        rotation = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
        centres[fields[9]] = -rotation.T @ np.array([tx, ty, tz])
    return centres


def ate(estimate, reference):
    """RMSE / median of centre errors after a least-squares Sim(3) (Umeyama)."""
    names = sorted(set(estimate) & set(reference))
    source = np.array([estimate[n] for n in names])
    target = np.array([reference[n] for n in names])
    ms, mt = source.mean(0), target.mean(0)
    u, s, vt = np.linalg.svd((target - mt).T @ (source - ms) / len(names))
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(u @ vt))
    rotation = u @ d @ vt
    scale = (s * np.diag(d)).sum() / ((source - ms) ** 2).sum() * len(names)
    errors = np.linalg.norm((scale * (rotation @ (source - ms).T)).T + mt - target, axis=1)
    return len(names), float(np.sqrt((errors ** 2).mean())), float(np.median(errors))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("workspace", type=Path)
    parser.add_argument("dataset", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--matches", choices=("spatial", "tracks"), default="spatial")
    parser.add_argument("--reference", type=Path)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    import pycolmap

    folders = sorted((args.workspace / "features").iterdir())
    if not folders:
        sys.exit(f"{args.workspace}/features holds no features (run g3ar with them kept)")
    features = folders[0]
    images = args.dataset / "images"
    model = pycolmap.Reconstruction(str(args.workspace / "exports" / "colmap"))
    names = sorted(p.name for p in images.iterdir() if (features / (p.name + ".g3f")).exists())
    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    database = args.out / "database.db"
    pycolmap.Database.open(str(database)).close()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    pycolmap.import_images(str(database), str(images), pycolmap.CameraMode.AUTO, names, reader)
    start = time.perf_counter()
    with pycolmap.Database.open(str(database)) as db:
        cameras = {camera.camera_id: camera for camera in db.read_all_cameras()}
        image_of = {image.name: image for image in db.read_all_images()}
        for name, image in image_of.items():
            if args.matches == "tracks":
                break  # the keypoints are the exported 2-D points, below
            width, _, keypoints, descriptors = read_features(features / (name + ".g3f"))
            scale = cameras[image.camera_id].width / width  # to COLMAP's pixels (corner at 0, 0)
            db.write_keypoints(image.image_id, ((keypoints + 0.5) * scale).astype(np.float32))
            sift = np.clip(np.round(descriptors * 512), 0, 255).astype(np.uint8)
            db.write_descriptors(image.image_id,
                                 pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, sift))
        if args.matches == "tracks":
            # Every pair of observations of one g3ar point, as a verified match of that pair's keypoints
            # (the keypoints are the exported 2-D points, at the export's size).
            pairs = collections.defaultdict(list)
            for image in model.images.values():
                camera = model.cameras[image.camera_id]
                target = image_of[image.name]
                scale = cameras[target.camera_id].width / camera.width
                db.write_keypoints(target.image_id,
                                   (np.array([p.xy for p in image.points2D]) * scale).astype(np.float32))
            for point in model.points3D.values():
                elements = [(image_of[model.images[e.image_id].name].image_id, e.point2D_idx)
                            for e in point.track.elements]
                for (a, ka), (b, kb) in itertools.combinations(sorted(elements), 2):
                    pairs[(a, b)].append((ka, kb))
            for (a, b), matches in pairs.items():
                if len(matches) < 15:
                    continue
                matches = np.array(matches, dtype=np.uint32)
                db.write_matches(a, b, matches)
                geometry = pycolmap.TwoViewGeometry()
                geometry.config = pycolmap.TwoViewGeometryConfiguration.UNCALIBRATED
                geometry.inlier_matches = matches
                db.write_two_view_geometry(a, b, geometry)
    if args.matches == "spatial":
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = args.threads
        pairing = pycolmap.SpatialPairingOptions()
        pairing.max_num_neighbors = 15
        pairing.max_distance = 150
        pycolmap.match_spatial(str(database), matching_options=matching, pairing_options=pairing,
                               device=pycolmap.Device.cpu)
    print(f"database and {args.matches} matches: {time.perf_counter() - start:.0f} s", flush=True)
    start = time.perf_counter()
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = args.threads
    models = pycolmap.incremental_mapping(str(database), str(images), str(args.out / "sparse"), options)
    if not models:
        sys.exit("COLMAP's mapper found no model")
    best = max(models.values(), key=lambda m: m.num_reg_images())
    best.write_text(str(args.out))
    print(f"mapper: {time.perf_counter() - start:.0f} s")
    print(best.summary())
    if args.reference:
        count, rmse, median = ate(read_centres(args.out / "images.txt"), read_centres(args.reference / "images.txt"))
        g3ar_count, g3ar_rmse, g3ar_median = ate(read_centres(args.workspace / "exports" / "colmap" / "images.txt"),
                                                 read_centres(args.reference / "images.txt"))
        print(f"COLMAP on g3ar's features: ATE RMSE {rmse:.4f} m, median {median:.4f} m over {count} images")
        print(f"g3ar itself:               ATE RMSE {g3ar_rmse:.4f} m, median {g3ar_median:.4f} m over {g3ar_count} images")
    return 0


if __name__ == "__main__":
    sys.exit(main())
