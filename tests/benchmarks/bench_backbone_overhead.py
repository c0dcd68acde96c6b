"""What the C++ TorchScript backbone adds per chunk, against the same module called from Python.

    .venv/bin/python tests/benchmarks/bench_backbone_overhead.py DATASET [--views 95] [--repeats 5]

A VGGT-contract stand-in (the raw outputs of fixed cameras, so the network costs nothing and
the figures are the wrappers' own: reading and resizing images, conversion, checks, building the
ChunkPrediction) is exported with g3ar.export; build/cpp/tests/benchmarks/g3ar_bench_torch times
TorchScriptBackbone::Predict on a chunk of the dataset's first VIEWS images, and this script
times g3ar.backbones.ContractBackbone (the Python route) on the same chunk and file.
"""
import argparse
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import torch

import g3ar
import g3ar.backbones
import g3ar.export

sys.path.insert(0, str(pathlib.Path(__file__).parents[1] / "python"))
from test_backbone_conversions import VGGTStandIn, truth  # noqa: E402


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset")
    parser.add_argument("--views", type=int, default=95)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--build", default=str(pathlib.Path(__file__).parents[2] / "build" / "cpp"))
    args = parser.parse_args()
    images = g3ar.ImageCollection.from_dataset(args.dataset)
    views = min(args.views, len(images))
    chunk = g3ar.Chunk()
    chunk.chunk_id = 0
    chunk.core_images = chunk.members = list(range(views))
    first, _ = g3ar.load_model_inputs(images, [0], g3ar.ModelInputOptions())  # vggt-crop at 518
    h, w = first.shape[2], first.shape[3]
    q, cam, fx, fy, _ = truth(0)
    n = views
    reps = (n + q.shape[0] - 1) // q.shape[0]
    q, cam, fx, fy = q.repeat(reps, 1)[:n], cam.repeat(reps, 1, 1)[:n], fx.repeat(reps)[:n], fy.repeat(reps)[:n]
    pose_enc = torch.cat([cam[:, :, 3], q, (2 * torch.atan((h / 2) / fy))[:, None],
                          (2 * torch.atan((w / 2) / fx))[:, None]], dim=1).float()
    stand_in = VGGTStandIn(pose_enc, 2 + torch.rand(n, h, w), 1 + torch.rand(n, h, w))
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "stand_in.pt"
        g3ar.export.export(g3ar.export.VGGTContract(stand_in), path, method="script")
        binary = pathlib.Path(args.build) / "tests" / "benchmarks" / "g3ar_bench_torch"
        cpp = subprocess.run([str(binary), str(path), args.dataset, str(views), str(args.repeats)],
                             capture_output=True, text=True, check=True).stdout.strip()
        backbone = g3ar.backbones.ContractBackbone(torch.jit.load(str(path)))
        backbone.predict(images, chunk)
        seconds = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            backbone.predict(images, chunk)
            seconds.append(time.perf_counter() - start)
    print(f"chunk of {views} images at {w}x{h} (vggt-crop), stand-in network")
    print(f"  C++ TorchScriptBackbone:  {cpp}")
    print(f"  Python ContractBackbone:  median {statistics.median(seconds):.4f} s, min {min(seconds):.4f} s per chunk")


if __name__ == "__main__":
    main()
