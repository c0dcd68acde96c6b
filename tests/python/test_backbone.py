import numpy as np
import pytest

import g3ar


def make_prediction(rng):
    prediction = g3ar.ChunkPrediction()
    prediction.chunk_id = 4
    prediction.backbone = "py-test"
    prediction.height, prediction.width = 6, 8
    prediction.scale_kind = "metric"
    prediction.confidence_kind = "sigmoid"
    image = g3ar.ImagePrediction()
    image.image_id = 11
    image.cam_from_chunk = g3ar.Rigid3d.from_quat_wxyz(rng.normal(size=4), [1.0, 2.0, 3.0])
    image.K = np.array([[10.0, 0, 4], [0, 10.0, 3], [0, 0, 1]])
    image.to_original = g3ar.ModelToOriginal(scale_x=4.0, scale_y=4.0, offset_x=1.5, offset_y=1.5,
                                             original_width=32, original_height=24)
    image.depth = rng.uniform(1, 2, size=(6, 8)).astype(np.float32)
    image.confidence = rng.uniform(0, 1, size=(6, 8)).astype(np.float32)
    image.confidence_normalized = image.confidence
    image.valid = np.ones((6, 8), dtype=np.uint8)
    image.set_keypoints(np.array([3, 5], dtype=np.uint32), np.array([[1.0, 2.0], [3.5, 4.5]]),
                        np.array([1.5, 2.5]), np.array([0.5, 1.0], dtype=np.float32))
    prediction.images.append(image)
    return prediction


def test_prediction_round_trip_compares_every_field(tmp_path, rng):
    prediction = make_prediction(rng)
    prediction.save(tmp_path / "p.g3p")
    loaded = g3ar.ChunkPrediction.load(tmp_path / "p.g3p")
    assert (loaded.chunk_id, loaded.backbone, loaded.height, loaded.width) == (4, "py-test", 6, 8)
    assert loaded.scale_kind == g3ar.ScaleKind.metric
    assert loaded.confidence_kind == g3ar.ConfidenceKind.sigmoid
    a, b = prediction.images[0], loaded.images[0]
    np.testing.assert_array_equal(a.cam_from_chunk.matrix(), b.cam_from_chunk.matrix())
    for field in ["K", "depth", "confidence", "confidence_normalized", "valid", "keypoint_ids",
                  "keypoint_uv", "keypoint_depth", "keypoint_confidence"]:
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert a.to_original == b.to_original


def test_prediction_loads_some_images_rasters_only(tmp_path, rng):
    prediction = make_prediction(rng)
    prediction.save(tmp_path / "p.g3p")
    light = g3ar.ChunkPrediction.load(tmp_path / "p.g3p", rasters_of=set())
    image = light.images[0]
    assert not image.is_dense and image.num_keypoints == 0
    assert image.unread_samples == 48
    np.testing.assert_array_equal(image.cam_from_chunk.matrix(), prediction.images[0].cam_from_chunk.matrix())
    full = g3ar.ChunkPrediction.load(tmp_path / "p.g3p", rasters_of={11})
    np.testing.assert_array_equal(full.images[0].depth, prediction.images[0].depth)
    assert full.images[0].unread_samples == 0


def test_rasters_are_views_not_copies(rng):
    prediction = make_prediction(rng)
    image = prediction.images[0]
    depth = image.depth
    assert depth.dtype == np.float32 and depth.shape == (6, 8)
    assert not depth.flags.owndata  # a view into the C++ raster
    assert np.shares_memory(depth, image.depth)


def test_truncated_prediction_file_is_rejected(tmp_path, rng):
    make_prediction(rng).save(tmp_path / "p.g3p")
    data = (tmp_path / "p.g3p").read_bytes()
    (tmp_path / "t.g3p").write_bytes(data[:-40])
    with pytest.raises(ValueError, match="truncated"):
        g3ar.ChunkPrediction.load(tmp_path / "t.g3p")
    corrupt = bytearray(data)
    corrupt[len(corrupt) // 2] ^= 0xFF
    (tmp_path / "c.g3p").write_bytes(bytes(corrupt))
    with pytest.raises(ValueError, match="CRC-32"):
        g3ar.ChunkPrediction.load(tmp_path / "c.g3p")


def test_contract_violations_name_the_field(rng):
    prediction = make_prediction(rng)
    prediction.images[0].confidence = np.ones((5, 8), dtype=np.float32)
    with pytest.raises(ValueError, match="'confidence' is 5x8"):
        prediction.check()
