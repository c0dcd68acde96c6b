"""The harness's datasets: synthetic surveys (made once with `g3ar synth`, reused when present)
and nested subsets of one survey for the scaling runs."""
import csv
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from .._files import copy_file, write_text

def synthetic_dataset(preset: str, data_root: Path, seed: int = 1, log=print) -> Path:
    """DATA_ROOT/PRESET, rendered by `g3ar synth` unless it is already there with this version of
    the ground truth (an older one is rendered again: its points.ply lacks geometry the images
    show, docs/synth.md)."""
    folder = Path(data_root) / preset
    survey = folder / "gt" / "survey.json"
    if survey.exists():
        recorded = json.loads(survey.read_text())
        if recorded.get("preset") != preset or int(recorded.get("seed", -1)) != seed:
            raise RuntimeError(f"{folder} holds another survey ({recorded.get('preset')}, seed {recorded.get('seed')}); "
                               "remove it or choose another --data folder")
        from .. import _core
        version = int(recorded.get("ground_truth_version", 1))
        if version >= _core.GROUND_TRUTH_VERSION:
            return folder
        log(f"{folder} has ground truth version {version}, older than {_core.GROUND_TRUTH_VERSION}: rendering it again")
        shutil.rmtree(folder)
    log(f"rendering the '{preset}' survey into {folder} (once)")
    command = [os.environ["G3AR_BIN"]] if os.environ.get("G3AR_BIN") else [sys.executable, "-m", "g3ar"]
    subprocess.run(command + ["synth", "--preset", preset, "--seed", str(seed), "--out", str(folder), "--quiet"],
                   check=True)
    return folder


def _read_colmap_images(path: Path) -> List[Tuple[List[str], str]]:
    """(pose line fields, points line) per image of a COLMAP images.txt."""
    lines = [line.rstrip("\n") for line in path.read_text().splitlines() if not line.startswith("#")]
    return [(lines[k].split(), lines[k + 1] if k + 1 < len(lines) else "") for k in range(0, len(lines), 2)
            if lines[k].strip()]


def camera_centres(images_txt: Path) -> Dict[str, np.ndarray]:
    """Camera centre (world) per image name of a COLMAP images.txt."""
    centres = {}
    for fields, _ in _read_colmap_images(images_txt):
        qw, qx, qy, qz, tx, ty, tz = map(float, fields[1:8])
        w, x, y, z = qw, qx, qy, qz
        rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                             [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                             [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        centres[fields[9]] = -rotation.T @ np.array([tx, ty, tz])
    return centres


def nested_subset(dataset: Path, count: int, out: Path) -> Path:
    """The `count` images of DATASET nearest (in max(|x|, |y|) of their true camera centres) to
    the survey's centre, as a dataset of its own: images linked, metadata.csv and gt/images.txt
    filtered, gt/survey.json kept (so the simulated backbone knows the survey). Smaller subsets
    are inside larger ones. No gt/points.ply: Chamfer is not part of the scaling runs."""
    dataset, out = Path(dataset), Path(out)
    centres = camera_centres(dataset / "gt" / "images.txt")
    if count > len(centres):
        raise ValueError(f"{dataset} has {len(centres)} images, fewer than {count}")
    names = sorted(centres)
    xy = np.array([centres[name][:2] for name in names])
    middle = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    distance = np.abs(xy - middle).max(axis=1)
    keep = {names[k] for k in np.argsort(distance, kind="stable")[:count]}
    marker = out / "gt" / "subset.json"
    if marker.exists() and json.loads(marker.read_text()) == {"source": str(dataset), "count": count}:
        return out
    if out.exists():
        shutil.rmtree(out)
    (out / "gt").mkdir(parents=True)
    for name in sorted(keep):
        target = out / "images" / name
        target.parent.mkdir(parents=True, exist_ok=True)
        os.symlink((dataset / "images" / name).resolve(), target)
    with open(dataset / "metadata.csv", newline="") as source:
        reader = csv.reader(source)
        sink = io.StringIO()
        writer = csv.writer(sink)
        header = next(reader)
        writer.writerow(header)
        file_column = header.index("file")
        for row in reader:
            if row[file_column] in keep:
                writer.writerow(row)
    write_text(out / "metadata.csv", sink.getvalue())
    copy_file(dataset / "gt" / "survey.json", out / "gt" / "survey.json")
    copy_file(dataset / "gt" / "cameras.txt", out / "gt" / "cameras.txt")
    kept = [(fields, points) for fields, points in _read_colmap_images(dataset / "gt" / "images.txt")
            if fields[9] in keep]
    lines = [f"# Image list with two lines of data per image (a subset of {dataset})",
             f"# Number of images: {len(kept)}"]
    for fields, points in kept:
        lines += [" ".join(fields), points]
    write_text(out / "gt" / "images.txt", "\n".join(lines) + "\n")
    write_text(marker, json.dumps({"source": str(dataset), "count": count}))
    return out
