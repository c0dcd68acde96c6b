"""g3ar's COLMAP models read by the real COLMAP (pycolmap from PyPI): every camera and pose agree."""
import numpy as np
import pytest

import g3ar

pycolmap = pytest.importorskip("pycolmap")


def model(rng):
    cameras = [g3ar.Camera.from_field_of_view(1800, 1350, 70.0), g3ar.Camera.from_field_of_view(1620, 1215, 66.0)]
    cameras[0].camera_id, cameras[1].camera_id = 0, 1
    cameras[1].k1, cameras[1].k2 = -0.025, 0.003
    images = []
    for i in range(6):
        image = g3ar.ColmapImage()
        image.image_id, image.camera_id, image.name = i, 1 if i == 5 else 0, f"IMG_{i:04d}.jpg"
        q = rng.normal(size=4)
        image.cam_from_world = g3ar.Rigid3d.from_quat_wxyz(q / np.linalg.norm(q), rng.normal(scale=40.0, size=3))
        images.append(image)
    return cameras, images


def pose_matrix(image):
    pose = image.cam_from_world
    pose = pose() if callable(pose) else pose
    return np.asarray(pose.matrix())


@pytest.mark.parametrize("kind", ["text", "binary"])
def test_pycolmap_reads_g3ar_models(tmp_path, rng, kind):
    cameras, images = model(rng)
    write = g3ar.write_colmap_text_model if kind == "text" else g3ar.write_colmap_binary_model
    write(tmp_path / kind, cameras, images)
    reconstruction = pycolmap.Reconstruction(str(tmp_path / kind))
    assert len(reconstruction.cameras) == 2 and len(reconstruction.images) == 6
    for camera in cameras:
        theirs = reconstruction.cameras[camera.camera_id + 1]
        assert (theirs.width, theirs.height) == (camera.width, camera.height)
        if camera.k1 != 0:  # one focal length, k1 and k2
            assert theirs.model_name == "RADIAL" and g3ar.colmap_camera_model(camera) == 3
            expected = [camera.fx, camera.cx + 0.5, camera.cy + 0.5, camera.k1, camera.k2]
        else:
            assert theirs.model_name == "PINHOLE"
            expected = [camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5]  # COLMAP's pixel centres
        np.testing.assert_allclose(theirs.params, expected, rtol=1e-14, atol=1e-12)
    for image in images:
        theirs = reconstruction.images[image.image_id + 1]
        assert theirs.name == image.name and theirs.camera_id == image.camera_id + 1
        np.testing.assert_allclose(pose_matrix(theirs), image.cam_from_world.matrix3x4(), atol=1e-12)
    if kind == "binary":
        cams, imgs, points = g3ar.read_colmap_binary_model(tmp_path / kind)
        assert points == [] and [c.fx for c in cams] == [c.fx for c in cameras]
        assert [i.name for i in imgs] == [i.name for i in images]


@pytest.mark.parametrize("kind", ["text", "binary"])
def test_pycolmap_reads_tracks_and_their_reprojection_errors(tmp_path, rng, kind):
    """Points with tracks: pycolmap's reprojection errors are g3ar's, cameras SIMPLE_RADIAL / OPENCV."""
    simple = g3ar.Camera.from_field_of_view(1600, 1200, 70.0)
    simple.camera_id, simple.k1 = 0, -0.04
    opencv = g3ar.Camera.from_field_of_view(1600, 1200, 66.0)
    opencv.camera_id, opencv.k1, opencv.fy = 1, 0.01, opencv.fx * 1.002
    cameras = [simple, opencv]
    images = []
    for i in range(4):
        image = g3ar.ColmapImage()
        image.image_id, image.camera_id, image.name = i, i % 2, f"IMG_{i:04d}.jpg"
        # Looking down from 50 m, 5 m apart.
        image.cam_from_world = g3ar.Rigid3d.from_quat_wxyz([0.0, 1.0, 0.0, 0.0], [-5.0 * i, 0.0, 50.0])
        images.append(image)
    points, errors = [], {}
    for p in range(30):
        xyz = np.array([rng.uniform(-10, 25), rng.uniform(-10, 10), rng.uniform(-3, 3)])
        point = g3ar.ColmapPoint3D()
        point.point3D_id, point.xyz, point.color = p, xyz, [p, 100, 200]
        track, residuals = [], []
        for image in images:
            camera = cameras[image.camera_id]
            pixel = np.asarray(camera.img_from_cam(image.cam_from_world.matrix3x4() @ np.append(xyz, 1.0)))
            observed = pixel + rng.normal(scale=0.7, size=2)
            residuals.append(np.linalg.norm(observed - pixel))
            track.append((image.image_id, len(image.points2D)))
            image.points2D = image.points2D + [observed]
            image.point3D_ids = image.point3D_ids + [p]
        point.track, point.error = track, float(np.mean(residuals))
        errors[p] = residuals
        points.append(point)
    write = g3ar.write_colmap_text_model if kind == "text" else g3ar.write_colmap_binary_model
    write(tmp_path / kind, cameras, images, points)
    theirs = pycolmap.Reconstruction(str(tmp_path / kind))
    assert theirs.cameras[1].model_name == "SIMPLE_RADIAL" and theirs.cameras[2].model_name == "OPENCV"
    assert len(theirs.points3D) == 30 and theirs.compute_num_observations() == 120
    for point in points:
        mine = theirs.points3D[point.point3D_id + 1]
        np.testing.assert_allclose(mine.xyz, point.xyz)
        assert [(e.image_id - 1, e.point2D_idx) for e in mine.track.elements] == point.track
        assert list(mine.color) == list(point.color)
    # COLMAP recomputes every point's error from the cameras, poses and 2-D points: it is g3ar's.
    theirs.update_point_3d_errors()
    mean = np.mean([e for residuals in errors.values() for e in residuals])
    assert theirs.compute_mean_reprojection_error() == pytest.approx(mean, rel=1e-5)
    if kind == "binary":
        _, read_images, read_points = g3ar.read_colmap_binary_model(tmp_path / kind)
        assert [p.track for p in read_points] == [p.track for p in points]
        np.testing.assert_allclose(read_images[2].points2D, images[2].points2D, atol=1e-9)


def test_point_cloud_and_nerfstudio_exports(tmp_path, rng):
    import json
    reconstruction = g3ar.Reconstruction()
    reconstruction.points = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [5.0, 5.0, 5.0]], dtype=np.float32)
    reconstruction.colors = np.array([[10, 20, 30], [20, 40, 60], [1, 2, 3]], dtype=np.uint8)
    reconstruction.point_confidence = np.array([0.9, 0.2, 0.8], dtype=np.float32)
    reconstruction.point_component = [0, 0, 0]
    points, colors, confidence = g3ar.export_point_cloud(
        reconstruction, g3ar.PointCloudExportOptions(min_confidence=0.1, voxel_size=1.0))
    assert points.shape == (2, 3) and colors[0].tolist() == [15, 30, 45] and confidence[0] == pytest.approx(0.9)
    images = g3ar.ImageCollection.from_images(
        [g3ar.ImageInfo(name="a.jpg", sequence_id=0, frame=0)], ["f"], tmp_path / "images")
    image = g3ar.RegisteredImage()
    image.image_id = 0
    image.camera = g3ar.Camera.from_field_of_view(640, 480, 60.0)
    q = rng.normal(size=4)
    image.cam_from_world = g3ar.Rigid3d.from_quat_wxyz(q / np.linalg.norm(q), rng.normal(size=3))
    reconstruction.images = [image]
    g3ar.write_nerfstudio_transforms(tmp_path / "transforms.json", reconstruction, images)
    frame = json.loads((tmp_path / "transforms.json").read_text())["frames"][0]
    assert frame["file_path"] == "images/a.jpg"
    opencv_world_from_cam = np.array(frame["transform_matrix"]) @ np.diag([1.0, -1.0, -1.0, 1.0])
    np.testing.assert_allclose(np.linalg.inv(opencv_world_from_cam), image.cam_from_world.matrix(), atol=1e-9)


def test_georeference_a_synthetic_survey(tmp_path, rng):
    import g3ar.synth
    survey = g3ar.synth.make_scene("tiny", seed=3)
    images = survey.collection()
    truth = survey.ground_truth(images)
    world_from_true = g3ar.Sim3d(0.02, g3ar.Rigid3d.from_quat_wxyz([0.9, 0.1, -0.3, 0.2], np.zeros(3)).rotation,
                                 np.array([3.0, -1.0, 2.0]))
    reconstruction = g3ar.Reconstruction()
    registered = []
    for t in truth:
        r = g3ar.RegisteredImage()
        r.image_id, r.camera = t.image_id, t.camera
        r.cam_from_world = world_from_true.transform_camera_pose(t.cam_from_world)
        registered.append(r)
    reconstruction.images = registered
    fits = g3ar.georeference(reconstruction, images)
    assert len(fits) == 1 and fits[0].num_images == len(images)
    # The survey's world is ENU at its own origin, in metres: carry the true centres into the
    # georeferenced frame and compare (the GPS the fit used is metres noisy, the fit averages it).
    enu = g3ar.EnuFrame(fits[0].origin)
    errors = []
    for image, t in zip(reconstruction.images, truth):
        geodetic = survey.enu.geodetic_from_enu(t.projection_center())
        errors.append(np.linalg.norm(image.projection_center() - enu.enu_from_geodetic(geodetic)))
    assert np.median(errors) < 2.0 and fits[0].median_error_m < 10.0
    assert fits[0].enu_from_world.scale == pytest.approx(50.0, rel=0.02)
    # The georeferenced reconstruction as COLMAP models, read back by COLMAP itself.
    for kind in ("text", "binary"):
        g3ar.export_colmap_model(tmp_path / kind, reconstruction, images, getattr(g3ar.ColmapFormat, kind))
        theirs = pycolmap.Reconstruction(str(tmp_path / kind))
        assert len(theirs.cameras) == 1 and len(theirs.images) == len(images)  # one shared camera
        camera = reconstruction.images[0].camera
        np.testing.assert_allclose(theirs.cameras[1].params, [camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5])
        for image in reconstruction.images:
            mine = theirs.images[image.image_id + 1]
            assert mine.name == images.image(image.image_id).name
            np.testing.assert_allclose(pose_matrix(mine), image.cam_from_world.matrix3x4(), atol=1e-9)
