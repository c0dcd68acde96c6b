"""The DA3 route against the real depth-anything-3 package (scripts/setup_da3.sh installs it):
a randomly initialised da3-small runs through g3ar's adapter on a chunk of a synthetic survey and
gives a ChunkPrediction of the right shapes and conventions. Skipped where the package is absent."""
import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("depth_anything_3.api")

import g3ar  # noqa: E402
import g3ar.backbones  # noqa: E402
import g3ar.synth  # noqa: E402


def test_real_da3_small_predicts_a_synthetic_chunk(tmp_path):
    g3ar.synth.make_scene("tiny", seed=2, out=tmp_path / "ds", point_spacing=5.0)
    images = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    chunk = g3ar.Chunk()
    chunk.chunk_id = 1
    chunk.core_images = chunk.members = [0, 1, 2]
    backbone = g3ar.backbones.DA3(model_name="da3-small")
    assert backbone.name() == "da3"
    prediction = backbone.predict(images, chunk)
    g3ar.check_prediction_for_chunk(prediction, chunk)
    # 640 x 480 under DA3's upper-bound resize at 504: 504 x 378.
    assert (prediction.width, prediction.height) == (504, 378)
    assert prediction.confidence_kind == g3ar.ConfidenceKind.exp_plus_one
    assert prediction.pixel_convention == g3ar.PixelConvention.half_centers
    for image in prediction.images:
        assert image.depth.shape == (378, 504) and np.isfinite(image.depth).all()
        assert (image.confidence >= 1).all()  # 1 + exp(x)
        assert 0 <= image.confidence_normalized.min() and image.confidence_normalized.max() <= 1
        # The model pixel grid covers the original image: corners map to corners.
        assert np.allclose(image.to_original.apply([0.0, 0.0]), [0.0, 0.0], atol=1e-9)
        assert np.allclose(image.to_original.apply([504.0, 378.0]), [640.0, 480.0], atol=1e-9)
        rotation = image.cam_from_chunk.matrix()[:3, :3]
        assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
