#!/usr/bin/env python3
"""Writes the seed corpus of the fuzz targets (tests/fuzz, scripts/fuzz.sh) from a real run.

    python tests/fuzz/make_seeds.py --g3ar build/cpp/bin/g3ar --out CORPUS [--work DIR]

A seven-image subset of the synthetic `tiny` survey (two strips) goes through `g3ar run` (fast
preset, 250 features: files of a few kilobytes, which the fuzzer mutates quickly), its COLMAP
model is exported in binary too and its points as LAS, and a second run with 8 features gives
small feature files. Every file becomes the seed of the target that reads it, as it is (the raw
form) and, for the container files, in the form the targets rebuild the header and CRC of
(fuzz_common.h: the version byte, then the payload). The photos' EXIF/XMP seeds are the metadata segments of the real photos of
../shared/data (DJI and senseFly), in front of an 8 x 8 JPEG. Prints how many seeds each target
has.
"""
import argparse
import io
import json
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data"
HEADER = 24  # magic (8), version (4), head size (8), CRC-32 (4): core/binary_io.cc


def wrapped(data: bytes, sectioned: bool = False) -> bytes:
    """The container file as the targets' non-raw form: version byte, [head length,] payload."""
    version, head_size = struct.unpack_from("<IQ", data, 8)
    head, sections = data[HEADER:HEADER + head_size], data[HEADER + head_size:]
    if sectioned:
        return bytes([version]) + struct.pack("<I", len(head)) + head + sections
    return bytes([version]) + head + sections


def parts(*items: bytes) -> bytes:
    """Several files in one input (fuzz::Parts): each but the last after its 4-byte length."""
    out = b"".join(struct.pack("<I", len(item)) + item for item in items[:-1])
    return out + items[-1]


def metadata_segments(photo: Path) -> bytes:
    """The APPn segments (EXIF, XMP, ...) at the start of a JPEG."""
    data = photo.read_bytes()
    assert data[:2] == b"\xff\xd8", photo
    offset, segments = 2, b""
    while offset + 4 <= len(data) and data[offset] == 0xFF and 0xE0 <= data[offset + 1] <= 0xEF:
        length = struct.unpack_from(">H", data, offset + 2)[0]
        segments += data[offset:offset + 2 + length]
        offset += 2 + length
    return segments


def tiny_jpeg() -> bytes:
    from PIL import Image  # matplotlib's dependency, in the project's venv

    out = io.BytesIO()
    Image.new("RGB", (8, 8), (90, 120, 60)).save(out, "JPEG", quality=50)
    return out.getvalue()


def run(command: list, check: bool = True) -> None:
    done = subprocess.run([str(c) for c in command], capture_output=True, text=True)
    if check and done.returncode != 0:
        sys.exit(f"make_seeds: {' '.join(map(str, command))} failed:\n{done.stderr}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--g3ar", type=Path, default=ROOT / "build" / "cpp" / "bin" / "g3ar")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--work", type=Path)
    args = parser.parse_args()
    work = (args.work or Path(tempfile.mkdtemp(prefix="g3ar_seeds_"))).resolve()
    g3ar = args.g3ar.resolve()
    try:
        run([g3ar, "synth", "--preset", "tiny", "--seed", "1", "--out", work / "tiny", "-q"])
        dataset = work / "subset"
        (dataset / "images" / "nadir").mkdir(parents=True, exist_ok=True)
        # Frames 0-3 of the first strip and frames 11-13 beside them on the second, so that the GPS
        # positions span a plane (the LAS export needs it; images of one strip lie on a line).
        lines = (work / "tiny" / "metadata.csv").read_text().splitlines()
        rows = [lines[0]] + lines[1:5] + lines[12:15]
        (dataset / "metadata.csv").write_text("\n".join(rows) + "\n")
        for row in rows[1:]:
            name = row.split(",")[0]
            shutil.copy(work / "tiny" / "images" / name, dataset / "images" / name)
        for features, folder in [(250, "ws"), (8, "ws_small_features")]:
            (work / f"options_{features}.json").write_text(json.dumps({"features": {"max_features": features}}))
            shutil.rmtree(work / folder, ignore_errors=True)
            # Eight features match nothing: that run stops after the graph stage, which is all it is for.
            run([g3ar, "run", dataset, "--workspace", work / folder, "--preset", "fast", "--threads", "1", "-q",
                 "--options", work / f"options_{features}.json"], check=features != 8)
        ws = work / "ws"
        run([g3ar, "export", ws, "--format", "colmap-binary", "--out", work / "binary", "-q"])
        run([g3ar, "export", ws, "--format", "las", "--out", work / "points.las", "-q"])

        seeds: dict = {}
        add = lambda target, name, data: seeds.setdefault(target, {}).__setitem__(name, data)
        read = lambda path: Path(path).read_bytes()
        prediction = read(ws / "predictions" / "chunk_00000.g3p")
        add("prediction", "raw", prediction)
        add("prediction", "wrapped", wrapped(prediction, sectioned=True))
        for k, path in enumerate(sorted((work / "ws_small_features" / "features").rglob("*.g3f"))[:2]):
            add("features", f"raw_{k}", read(path))
            add("features", f"wrapped_{k}", wrapped(read(path)))
        graph, matches = read(ws / "graph" / "graph.g3g"), read(ws / "graph" / "matches.g3m")
        add("graph", "raw", parts(graph, matches))
        add("graph", "wrapped", parts(wrapped(graph), wrapped(matches)))
        for target, path in [("plan", ws / "chunks" / "plan.g3c"), ("reconstruction", ws / "merge" / "reconstruction.g3r")]:
            add(target, "raw", read(path))
            add(target, "wrapped", wrapped(read(path)))
        colmap = ws / "exports" / "colmap"
        add("colmap_text", "export", parts(*(read(colmap / f) for f in ["cameras.txt", "images.txt", "points3D.txt"])))
        add("colmap_binary", "export",
            parts(*(read(work / "binary" / f) for f in ["cameras.bin", "images.bin", "points3D.bin"])))
        for name in ["points.ply", "transforms_sparse.ply"]:
            add("ply", name, read(ws / "exports" / name))
        add("las", "export", read(work / "points.las"))
        add("manifest_csv", "metadata", read(dataset / "metadata.csv"))
        add("manifest_csv", "manifest", read(ws / "images" / "manifest.csv"))
        settings = json.loads((ws / "workspace.json").read_text())
        add("options_json", "workspace", json.dumps(settings["options"], indent=1).encode())
        add("options_json", "given", read(work / "options_250.json"))
        for path in sorted(ws.rglob("*.json")):
            if path.parent.name != "exports":
                add("workspace_records", str(path.relative_to(ws)).replace("/", "_"), read(path))
        jpeg = tiny_jpeg()
        add("exif", "plain", jpeg)
        for dataset_name in ["brighton_beach", "odm_seneca"]:
            folder = SHARED / dataset_name
            if not folder.exists():
                print(f"make_seeds: {folder} is absent; no {dataset_name} seeds", file=sys.stderr)
                continue
            photo = sorted((folder / "images").iterdir())[0]
            add("exif", dataset_name, jpeg[:2] + metadata_segments(photo) + jpeg[2:])
            rows = (folder / "metadata.csv").read_text().splitlines()[:5]
            add("manifest_csv", dataset_name, ("\n".join(rows) + "\n").encode())

        for target, files in sorted(seeds.items()):
            folder = args.out / target
            folder.mkdir(parents=True, exist_ok=True)
            for name, data in files.items():
                (folder / name).write_bytes(data)
            print(f"{target}: {len(files)} seeds, {max(len(d) for d in files.values())} bytes at most")
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
