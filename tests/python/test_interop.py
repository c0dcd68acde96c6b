"""pycolmap interop on a real run (brighton_beach): to_pycolmap gives COLMAP's own objects with
every pose, camera, point and track of the model, from_pycolmap brings them back field for field,
and registered images are found by name."""
import numpy as np
import pytest

import g3ar

pycolmap = pytest.importorskip("pycolmap")


def pose_matrix(image):
    pose = image.cam_from_world
    pose = pose() if callable(pose) else pose  # pycolmap 3.12+ makes it a method
    return np.asarray(pose.matrix())


def test_to_pycolmap_holds_every_image_camera_and_point(brighton):
    pipeline, _ = brighton
    merge = pipeline.merge()
    reconstruction, images = merge.reconstruction, pipeline.images()
    component = merge.largest_component()
    model = pipeline.to_pycolmap()
    ours = [image for image in reconstruction.images if image.component == component]
    sparse = [point for point in reconstruction.sparse_points if point.component == component]
    assert len(model.images) == len(ours) == 18
    assert len(model.points3D) == len(sparse) > 1000
    assert len(model.cameras) == 1  # one physical camera, one size
    assert next(iter(model.cameras.values())).model_name in ("SIMPLE_RADIAL", "RADIAL")
    for image in ours:
        theirs = model.images[image.image_id + 1]
        assert theirs.name == images.images[image.image_id].name
        np.testing.assert_allclose(pose_matrix(theirs), image.cam_from_world.matrix3x4(), atol=1e-9)
    # COLMAP's reprojection errors of g3ar's points: g3ar's own (the mean over the points).
    ours_error = np.mean([point.error_px for point in sparse])
    theirs_error = np.mean([point.error for point in model.points3D.values()])
    assert theirs_error == pytest.approx(ours_error, rel=1e-6)
    observations = sum(len(point.track) for point in sparse)
    assert sum(point.track.length() for point in model.points3D.values()) == observations


def test_from_pycolmap_round_trip_and_images_by_name(brighton):
    pipeline, _ = brighton
    reconstruction, images = pipeline.merge().reconstruction, pipeline.images()
    back, names = g3ar.from_pycolmap(pipeline.to_pycolmap())
    assert back.num_images == 18 and len(back.components) == 1
    for image in back.images:
        name = names.images[image.image_id].name
        original = pipeline.image(name)  # by name, through the dataset's collection
        assert original.image_id == images.find_image(name)
        np.testing.assert_allclose(image.cam_from_world.matrix3x4(), original.cam_from_world.matrix3x4(), atol=1e-12)
        assert (image.camera.width, image.camera.height) == (original.camera.width, original.camera.height)
        assert image.camera.fx == pytest.approx(original.camera.fx, rel=1e-12)
        assert image.camera.k1 == pytest.approx(original.camera.k1, abs=1e-12)
        assert back.image(name, names).image_id == image.image_id
    ours = sorted((tuple(p.position), sorted((images.images[o.image_id].name, o.keypoint) for o in p.track))
                  for p in reconstruction.sparse_points)
    theirs = sorted((tuple(p.position), sorted((names.images[o.image_id].name, o.keypoint) for o in p.track))
                    for p in back.sparse_points)
    assert len(ours) == len(theirs)
    for (xyz_a, track_a), (xyz_b, track_b) in zip(ours, theirs):
        np.testing.assert_allclose(xyz_a, xyz_b, atol=1e-9)
        assert [name for name, _ in track_a] == [name for name, _ in track_b]
    # Looked up by id and by name; unknown and unregistered images are KeyErrors that say which.
    assert pipeline.image(3).image_id == 3
    with pytest.raises(KeyError, match="no image named 'nope.jpg'"):
        pipeline.image("nope.jpg")
    first = reconstruction.images[0]
    fewer = g3ar.Reconstruction()
    fewer.images = list(reconstruction.images[1:])
    with pytest.raises(KeyError, match="was not registered"):
        fewer.image(images.images[first.image_id].name, images)
    with pytest.raises(TypeError, match="needs the ImageCollection"):
        fewer.image("DJI_0018.JPG")
