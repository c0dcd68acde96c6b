"""Python objects as backbones in the C++ chunk scheduler: several devices, retry, isolation."""
import threading

import numpy as np
import pytest

import g3ar


def make_images(n):
    infos = []
    for k in range(n):
        info = g3ar.ImageInfo()
        info.name = f"{k}.jpg"
        info.sequence_id = 0
        info.frame = k
        infos.append(info)
    return g3ar.ImageCollection.from_images(infos, ["f"])


class FlakyBackbone(g3ar.Backbone):
    """Marks every member unregistered; fails chunk ids listed in `failures` that many times."""

    def __init__(self, name, failures):
        super().__init__()
        self._name = name
        self.failures = dict(failures)
        self.seen = []
        self.threads = set()

    def name(self):
        return self._name

    def predict(self, images, chunk):
        self.seen.append(chunk.chunk_id)
        self.threads.add(threading.get_ident())
        if self.failures.get(chunk.chunk_id, 0) > 0:
            self.failures[chunk.chunk_id] -= 1
            raise RuntimeError(f"device lost on chunk {chunk.chunk_id}")
        prediction = g3ar.ChunkPrediction()
        prediction.chunk_id = chunk.chunk_id
        prediction.backbone = self._name
        prediction.height = prediction.width = 4
        for i in chunk.members:
            image = g3ar.ImagePrediction()
            image.image_id = i
            image.registered = False
            prediction.images.append(image)
        return prediction


def test_lpt_assignment_matches_the_hand_computation():
    assert g3ar.assign_longest_processing_time([95, 40, 95, 60, 75, 30], 3) == [[0, 1], [2, 5], [4, 3]]


def test_python_backbones_run_on_two_devices_with_retry_and_isolation():
    images = make_images(30)
    sizes = [12, 5, 9, 4]
    chunks, start = [], 0
    for k, size in enumerate(sizes):
        chunk = g3ar.Chunk()
        chunk.chunk_id = k
        chunk.core_images = list(range(start, start + size))
        chunk.members = chunk.core_images
        chunks.append(chunk)
        start += size
    # Both devices fail chunk 2 always and chunk 1 once, so the outcome is the same whichever
    # device takes which (a retry stays on its device).
    a = FlakyBackbone("a", {2: 5, 1: 1})
    b = FlakyBackbone("b", {2: 5, 1: 1})
    finished = []
    result = g3ar.ChunkScheduler([a, b]).run(images, chunks, lambda p: finished.append(p.chunk_id))
    # By decreasing size {12, 9, 5, 4} (ids 0, 2, 1, 3), each to the first free device: each device
    # takes its chunks in that order, each chunk twice when it failed once or more.
    order = [0, 2, 1, 3]
    for device in (a, b):
        assert [order.index(c) for c in device.seen] == sorted(order.index(c) for c in device.seen)
    assert sorted(a.seen + b.seen) == [0, 1, 1, 2, 2, 3]
    assert result.failed == [2]
    assert sorted(p.chunk_id for p in result.predictions) == [0, 1, 3] == sorted(finished)
    records = {r.chunk_id: r for r in result.records}
    assert records[1].attempts == 2 and records[1].succeeded
    assert not records[2].succeeded and "device lost on chunk 2" in records[2].error
    assert a.threads.isdisjoint(b.threads)  # each device on its own thread


def test_simulated_backbone_is_a_backbone():
    assert issubclass(g3ar.SimulatedBackbone, g3ar.Backbone)


def test_model_input_layout_from_python():
    options = g3ar.ModelInputOptions(rule="upper-bound-resize", target_size=504)
    layout = g3ar.plan_model_input(1800, 1350, options)
    assert (layout.model_width, layout.model_height) == (504, 378)
    mapping = layout.to_original(g3ar.PixelConvention.integer_centers)
    assert np.allclose(mapping.apply([0.0, 0.0]), [(0.5) * 1800 / 504 - 0.5, 0.5 * 1350 / 378 - 0.5])
