"""COLMAP through pycolmap (PyPI) on the CPU, as a user would run it on an aerial set: SIFT
extraction once, then spatial (GPS) or sequential (frame order) matching, then the incremental
mapper or the global mapper (GLOMAP, part of COLMAP since 3.13). Every step is timed."""
import csv
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from .._files import copy_file

@dataclass
class ColmapRun:
    matching: str
    mapper: str
    ok: bool
    error: str = ""
    seconds: Dict[str, float] = field(default_factory=dict)  # extract (shared), match, map
    registered: int = 0
    models: int = 0
    model_folder: str = ""  # the largest model, COLMAP text
    centres: Dict[str, List[float]] = field(default_factory=dict)  # camera centre per image name

    @property
    def total_seconds(self) -> float:
        return sum(self.seconds.values())

    def todict(self) -> Dict:
        out = {k: v for k, v in self.__dict__.items() if k != "centres"}
        out["total_seconds"] = self.total_seconds
        return out


def frame_ordered_names(dataset: Path) -> List[str]:
    """Image names by (sequence, frame) from metadata.csv, else sorted file names."""
    manifest = Path(dataset) / "metadata.csv"
    if manifest.exists():
        with open(manifest, newline="") as f:
            rows = list(csv.DictReader(f))
        if rows and "file" in rows[0]:
            def key(row):
                frame = row.get("frame") or ""
                return (row.get("sequence") or "", int(frame) if frame.strip().lstrip("-").isdigit() else 0, row["file"])
            return [row["file"] for row in sorted(rows, key=key)]
    return sorted(p.name for p in (Path(dataset) / "images").iterdir() if p.is_file())


def run_colmap(dataset: Path, work: Path, matchings=("spatial", "sequential"), mappers=("incremental", "global"),
               threads: int = -1, max_image_size: int = 2000, max_features: int = 4096,
               spatial_neighbors: int = 15, spatial_distance: float = 150.0, log=print) -> List[ColmapRun]:
    import pycolmap

    pycolmap.logging.minloglevel = 1  # warnings and errors only; the harness logs the steps
    dataset, work = Path(dataset), Path(work)
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    images = dataset / "images"
    names = frame_ordered_names(dataset)
    database = work / "features.db"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = max_image_size
    extraction.num_threads = threads
    extraction.sift.max_num_features = max_features
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    log(f"  COLMAP: extracting SIFT from {len(names)} images")
    start = time.perf_counter()
    pycolmap.extract_features(database, images, image_names=names, camera_mode=pycolmap.CameraMode.AUTO,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    extract_seconds = time.perf_counter() - start
    with pycolmap.Database.open(database) as db:
        priors = db.num_pose_priors()
    runs = []
    for matching in matchings:
        matched = work / f"{matching}.db"
        copy_file(database, matched)
        matching_options = pycolmap.FeatureMatchingOptions()
        matching_options.num_threads = threads
        log(f"  COLMAP: {matching} matching")
        start = time.perf_counter()
        error = ""
        try:
            if matching == "spatial":
                if priors == 0:
                    raise RuntimeError("no GPS pose priors in the database (images without EXIF GPS)")
                pairing = pycolmap.SpatialPairingOptions()
                pairing.max_num_neighbors = spatial_neighbors
                pairing.max_distance = spatial_distance
                pycolmap.match_spatial(matched, matching_options=matching_options, pairing_options=pairing,
                                       device=pycolmap.Device.cpu)
            elif matching == "sequential":
                pycolmap.match_sequential(matched, matching_options=matching_options,
                                          pairing_options=pycolmap.SequentialPairingOptions(),
                                          device=pycolmap.Device.cpu)
            else:
                raise ValueError(f"unknown matching '{matching}' (spatial | sequential)")
        except Exception as exc:  # a failed configuration is a result, not the end of the harness
            error = f"{type(exc).__name__}: {exc}"
        match_seconds = time.perf_counter() - start
        for mapper in mappers:
            run = ColmapRun(matching, mapper, ok=not error, error=error,
                            seconds={"extract": extract_seconds, "match": match_seconds})
            runs.append(run)
            if error:
                continue
            database_copy = work / f"{matching}_{mapper}.db"
            copy_file(matched, database_copy)
            output = work / f"{matching}_{mapper}"
            output.mkdir()
            log(f"  COLMAP: {mapper} mapping after {matching} matching")
            start = time.perf_counter()
            try:
                if mapper == "incremental":
                    options = pycolmap.IncrementalPipelineOptions()
                    options.num_threads = threads
                    models = pycolmap.incremental_mapping(database_copy, images, output, options=options)
                elif mapper == "global":
                    options = pycolmap.GlobalPipelineOptions()
                    options.num_threads = threads
                    models = pycolmap.global_mapping(database_copy, images, output, options=options)
                else:
                    raise ValueError(f"unknown mapper '{mapper}' (incremental | global)")
            except Exception as exc:
                run.ok, run.error = False, f"{type(exc).__name__}: {exc}"
                models = {}
            run.seconds["map"] = time.perf_counter() - start
            run.models = len(models)
            if not models:
                run.ok = False
                run.error = run.error or "no model"
                continue
            largest = max(models.values(), key=lambda model: model.num_reg_images())
            run.registered = largest.num_reg_images()
            text = output / "largest_text"
            text.mkdir()
            largest.write_text(str(text))
            run.model_folder = str(text)
            for image in largest.images.values():
                if image.has_pose:
                    run.centres[image.name] = list(np.asarray(image.projection_center(), dtype=float))
    return runs
