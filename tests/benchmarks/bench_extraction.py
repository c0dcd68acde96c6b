"""Feature extraction per image on real photos: g3ar's SIFT settings (the paper and fast presets'),
with and without reduced JPEG decoding, and COLMAP's own extraction (pycolmap) on the same photos
and threads, in one run. Prints milliseconds per image and the keypoints found.

    .venv/bin/python tests/benchmarks/bench_extraction.py ../shared/data/odm_seneca --threads 2
"""
import argparse
import pathlib
import shutil
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

import g3ar


def g3ar_extraction(paths, options, threads):
    matcher = g3ar.SiftMatcher(options)
    g3ar.set_thread_limit(1)  # one OpenCV thread per image; `threads` images at once
    counts = []
    start = time.perf_counter()
    with ThreadPoolExecutor(threads) as pool:
        for features in pool.map(lambda p: matcher.extract(str(p)), paths):
            counts.append(len(features))
    seconds = time.perf_counter() - start
    g3ar.set_thread_limit(0)
    return seconds, counts


def colmap_extraction(paths, threads, max_image_size):
    import pycolmap

    pycolmap.logging.minloglevel = 2  # warnings and errors only

    with tempfile.TemporaryDirectory() as scratch:
        scratch = pathlib.Path(scratch)
        (scratch / "images").mkdir()
        for p in paths:
            shutil.copy(p, scratch / "images" / p.name)
        options = pycolmap.FeatureExtractionOptions()
        options.num_threads = threads
        options.max_image_size = max_image_size
        start = time.perf_counter()
        pycolmap.extract_features(scratch / "db.db", scratch / "images", extraction_options=options,
                                  device=pycolmap.Device.cpu)
        seconds = time.perf_counter() - start
        db = pycolmap.Database.open(str(scratch / "db.db"))
        counts = [db.num_keypoints_for_image(image.image_id) for image in db.read_all_images()]
        db.close()
    return seconds, counts


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", type=pathlib.Path)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--limit", type=int, default=0, help="first N photos only")
    parser.add_argument("--no-colmap", action="store_true")
    parser.add_argument("--upscale", type=int, default=0,
                        help="measure on copies resized to this width (e.g. 5472, a 20 MP drone photo; Pillow, JPEG 92)")
    args = parser.parse_args(argv)
    paths = sorted(p for p in (args.dataset / "images").rglob("*") if p.suffix.lower() in (".jpg", ".jpeg"))
    if args.limit:
        paths = paths[:args.limit]
    if args.upscale:
        from PIL import Image

        scratch = pathlib.Path(tempfile.mkdtemp(prefix="g3ar_bench_upscaled_"))
        upscaled = []
        for p in paths:
            with Image.open(p) as image:
                size = (args.upscale, round(image.height * args.upscale / image.width))
                image.convert("RGB").resize(size, Image.BICUBIC).save(scratch / p.name, quality=92)
            upscaled.append(scratch / p.name)
        paths = upscaled
    if not paths:
        sys.exit(f"no JPEG photos under {args.dataset / 'images'}")
    print(f"{len(paths)} photos from {args.dataset}{f' resized to {args.upscale} px wide' if args.upscale else ''}, "
          f"{args.threads} threads")
    print(f"{'extraction':<78} {'ms/image':>9} {'keypoints (median)':>19}", flush=True)
    rows = []

    def show(name, seconds, counts):
        rows.append((name, seconds, counts))
        print(f"{name:<78} {1000 * seconds / len(paths):9.1f} {statistics.median(counts):19.0f}", flush=True)

    for preset in ("paper", "fast"):
        for reduced in (False, True):
            options = g3ar.PipelineOptions.preset_options(preset).features
            options.reduced_decode = reduced
            seconds, counts = g3ar_extraction(paths, options, args.threads)
            show(f"g3ar {preset} ({options.max_image_size} px, first octave {options.first_octave}, "
                 f"reduced decode {'on' if reduced else 'off'})", seconds, counts)
    if not args.no_colmap:
        try:
            seconds, counts = colmap_extraction(paths, args.threads, 1600)
            show("COLMAP (pycolmap, 1600 px, its defaults)", seconds, counts)
        except ImportError:
            print("pycolmap is not installed: COLMAP's extraction not measured")


if __name__ == "__main__":
    main()
