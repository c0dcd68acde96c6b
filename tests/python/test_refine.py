"""The global refinement from Python: a keypoint callable and a dict of matches refine a perturbed model."""
import numpy as np
import pytest

import g3ar


def nadir_block(rng, noise=0.3):
    camera = g3ar.Camera.from_field_of_view(800, 600, 70.0)
    camera.k1 = -0.03
    points = np.column_stack([rng.uniform(-20, 45, 800), rng.uniform(-15, 35, 800), rng.uniform(-8, 8, 800)])
    truth, keypoints, seen = [], [], []
    for row in range(3):
        for col in range(4):
            centre = np.array([10.0 * col, 10.0 * row, 50.0 + 12.0 * (row - 1)])
            rotation = np.diag([1.0, -1.0, -1.0])  # looking down
            pose = g3ar.Rigid3d.from_quat_wxyz([0.0, 1.0, 0.0, 0.0], -rotation @ centre)
            pixels, ids = [], {}
            for p, xyz in enumerate(points):
                uv = np.asarray(camera.img_from_cam(pose.matrix3x4() @ np.append(xyz, 1.0)))
                if 0 <= uv[0] < 800 and 0 <= uv[1] < 600:
                    ids[p] = len(pixels)
                    pixels.append(uv + rng.normal(scale=noise, size=2))
            truth.append(pose)
            keypoints.append(np.asarray(pixels, dtype=np.float32))
            seen.append(ids)
    matches = {}
    for a in range(len(truth)):
        for b in range(a + 1, len(truth)):
            shared = sorted((seen[a][p], seen[b][p]) for p in seen[a] if p in seen[b])
            if len(shared) >= 20:
                matches[(a << 32) | b] = shared
    return camera, truth, keypoints, matches, seen


def block_collection(num_images):
    """The block's images (one flight) and an empty model with one component of them all."""
    images = g3ar.ImageCollection.from_images(
        [g3ar.ImageInfo(name=f"{i}.jpg", sequence_id=0, frame=i) for i in range(num_images)], ["block"])
    reconstruction = g3ar.Reconstruction()
    component = g3ar.ReconstructionComponent()
    component.num_images = num_images
    reconstruction.components = [component]
    return images, reconstruction


def ate(reconstruction, truth):
    estimated = reconstruction.projection_centers()
    reference = np.array([truth[i.image_id].inverse().translation for i in reconstruction.images])
    return g3ar.compute_ate(estimated, reference).rmse


def test_refine_reconstruction_from_python(rng):
    camera, truth, keypoints, matches, _ = nadir_block(rng)
    images, reconstruction = block_collection(len(truth))
    registered = []
    for i, pose in enumerate(truth):
        image = g3ar.RegisteredImage()
        image.image_id, image.camera = i, g3ar.Camera.from_field_of_view(800, 600, 72.0)  # focal 3.5% off
        image.camera.k1 = camera.k1  # known distortion: focal length and height are then separable
        centre = pose.inverse().translation + rng.normal(scale=0.3, size=3)
        image.cam_from_world = g3ar.Rigid3d.from_quat_wxyz([0.0, 1.0, 0.0, 0.0], -np.diag([1.0, -1.0, -1.0]) @ centre)
        registered.append(image)
    reconstruction.images = registered
    before = ate(reconstruction, truth)
    calls = []

    def source(image_id):
        calls.append(image_id)
        return keypoints[image_id]

    assert g3ar.RefineOptions().robust_rounds == -1  # every round robust, unless the residuals' tail is light
    assert g3ar.RefineOptions().squared_loss_max_outlier_share == 0.008
    defaults = g3ar.RefineOptions()
    assert not defaults.guided_new_tracks and defaults.guided_max_reprojection_px == 4.0
    assert defaults.polish_selection_min_observations == 0
    # The fast preset (what `large` is measured with) trades the guided matches, iterations and the
    # intrinsics' polish for time; the paper preset keeps the defaults.
    fast = g3ar.PipelineOptions.preset_options("fast").merge.refine
    assert defaults.polish_intrinsics and defaults.guided_matching and defaults.max_iterations == 30
    assert (fast.polish_intrinsics, fast.guided_matching, fast.max_iterations) == (False, False, 15)
    assert g3ar.PipelineOptions.preset_options("paper").merge.refine.polish_intrinsics
    with pytest.raises(ValueError, match="guided_max_reprojection_px"):
        g3ar.RefineOptions(guided_max_reprojection_px=0.0).check()
    assert not g3ar.RefineOptions().refine_k2 and g3ar.RefineOptions(refine_k2=True).refine_k2  # RADIAL on request
    options = g3ar.RefineOptions(refine_distortion=False, num_threads=2, robust_rounds=1)
    summary = g3ar.refine_reconstruction(reconstruction, images, matches, source, options)
    assert summary.applied, summary.message
    assert sorted(calls) == list(range(len(truth)))  # each image's keypoints read once
    # The first round robust (Cauchy), the second squared (robust_rounds = 1).
    assert [r.robust for r in summary.rounds] == [True, False]
    # The robust round's tail is measured (Gaussian noise: nothing beyond 10x the median), the squared one's not.
    assert 0 <= summary.rounds[0].outlier_share <= 0.008 and summary.rounds[1].outlier_share == -1
    assert summary.cameras == 1 and summary.points == len(reconstruction.sparse_points) > 500
    assert summary.rounds[0].initial_rmse_px > 1.0 and summary.final_rmse_px < 0.4
    assert not summary.rounds[0].failed and not summary.rounds[0].stopped_early
    assert summary.rounds[0].solver_message and summary.rounds[0].invalid_steps >= 0
    after = ate(reconstruction, truth)
    assert before > 0.2 and after < 0.05, (before, after)
    assert reconstruction.images[0].camera.fx == pytest.approx(camera.fx, rel=0.005)
    track = reconstruction.sparse_points[0].track
    assert len(track) >= 2 and track[0].pixel.dtype == np.float32
    assert g3ar.RefineOptions(mode="none").mode == g3ar.RefineMode.none
    with pytest.raises(ValueError, match="unknown refinement 'lm'"):
        g3ar.RefineMode("lm")


def test_refine_track_selection_from_python(rng):
    """Round 1 adjusts selected tracks and refines the other points alone; round 2 polishes them all."""
    camera, truth, keypoints, matches, _ = nadir_block(rng)
    defaults = g3ar.RefineOptions()
    assert (defaults.track_selection_cell_px, defaults.track_selection_rounds, defaults.polish_iterations) == (100, 1, 5)
    # The block's few thousand observations are below the default track_selection_min_observations.
    options = g3ar.RefineOptions(refine_distortion=False, num_threads=2, track_selection_min_observations=0,
                                 track_selection_cell_px=200, track_selection_min_per_image=30,
                                 polish_iterations=15)  # the block's polishing round needs more than the default 5
    results = {}
    for name, opts in (("selected", options), ("every track", g3ar.RefineOptions(refine_distortion=False, num_threads=2))):
        images, reconstruction = block_collection(len(truth))
        registered = []
        for i, pose in enumerate(truth):
            image = g3ar.RegisteredImage()
            image.image_id, image.camera = i, camera
            centre = pose.inverse().translation + np.random.default_rng(i).normal(scale=0.3, size=3)
            image.cam_from_world = g3ar.Rigid3d.from_quat_wxyz([0.0, 1.0, 0.0, 0.0], -np.diag([1.0, -1.0, -1.0]) @ centre)
            registered.append(image)
        reconstruction.images = registered
        summary = g3ar.refine_reconstruction(reconstruction, images, matches, lambda i: keypoints[i], opts)
        assert summary.applied, summary.message
        results[name] = (summary, ate(reconstruction, truth))
    selected, every = results["selected"][0], results["every track"][0]
    first, second = selected.rounds[0], selected.rounds[1]
    assert first.points_refined_alone > 0 and first.points + first.points_refined_alone == selected.triangulated
    assert first.points < every.rounds[0].points / 2
    assert second.points_refined_alone == 0 and second.iterations <= options.polish_iterations + 1
    assert all(r.points_refined_alone == 0 for r in every.rounds)
    assert results["selected"][1] < 1.5 * results["every track"][1] + 0.005 < 0.06, {k: v[1] for k, v in results.items()}
    with pytest.raises(ValueError, match="track_selection_rounds"):
        g3ar.RefineOptions(track_selection_rounds=-2).check()


def test_refine_reconstruction_gps_priors_from_python(rng):
    """Priors on the centres, given as a dict, move a model that is 5 m off into their frame."""
    camera, truth, keypoints, matches, _ = nadir_block(rng)
    images, reconstruction = block_collection(len(truth))
    shift = np.array([4.0, -3.0, 0.0])
    registered = []
    for i, pose in enumerate(truth):
        image = g3ar.RegisteredImage()
        image.image_id, image.camera = i, camera
        image.cam_from_world = g3ar.Rigid3d.from_quat_wxyz(
            [0.0, 1.0, 0.0, 0.0], -np.diag([1.0, -1.0, -1.0]) @ (pose.inverse().translation + shift))
        registered.append(image)
    reconstruction.images = registered
    priors = {i: pose.inverse().translation + rng.normal(scale=0.5, size=3) for i, pose in enumerate(truth)}
    options = g3ar.RefineOptions(refine_distortion=False, num_threads=2)
    summary = g3ar.refine_reconstruction(reconstruction, images, matches, lambda i: keypoints[i], options,
                                         position_priors=priors, prior_components=[0])
    assert summary.applied, summary.message
    assert list(summary.prior_components) == [0] and summary.rounds[0].priors == len(truth)
    centres = reconstruction.projection_centers()
    reference = np.array([truth[i.image_id].inverse().translation for i in reconstruction.images])
    error = np.sqrt(((centres - reference) ** 2).sum(axis=1).mean())
    # From 5 m: twelve fixes of 0.5 m noise over a 30 x 20 m block hold position, heading and scale
    # to about a metre (1.07 m with this seed).
    assert error < 1.5, error
    with pytest.raises(ValueError, match="prior_sigma"):
        g3ar.RefineOptions(prior_sigma_horizontal_m=-1.0).check()


def test_refine_reconstruction_pose_guided_matching_from_python(rng):
    """Features and a matcher let the refinement match the pairs the graph left out: longer tracks."""
    camera, truth, keypoints, matches, seen = nadir_block(rng)
    # The graph verified neighbours along a row only, and found 40% of their matches.
    sparse = {}
    for key, shared in matches.items():
        a, b = key >> 32, key & 0xFFFFFFFF
        if b == a + 1 and a // 4 == b // 4:
            sparse[key] = [m for m in shared if rng.uniform() < 0.4]
    point_descriptors = rng.normal(size=(800, 32))
    features = []
    for i, pixels in enumerate(keypoints):
        f = g3ar.ImageFeatures()
        f.width, f.height, f.keypoints = 800, 600, pixels
        f.scales = np.full(len(pixels), 2.0, dtype=np.float32)
        d = np.zeros((len(pixels), 32))
        for p, k in seen[i].items():
            d[k] = point_descriptors[p] + rng.normal(scale=0.05, size=32)
        f.descriptors = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
        features.append(f)

    def run(with_features):
        images, reconstruction = block_collection(len(truth))
        registered = []
        for i, pose in enumerate(truth):
            image = g3ar.RegisteredImage()
            image.image_id, image.camera, image.cam_from_world = i, camera, pose
            registered.append(image)
        reconstruction.images = registered
        options = g3ar.RefineOptions(refine_distortion=False, num_threads=2)
        extra = dict(features=lambda i: features[i], matcher=g3ar.SiftMatcher()) if with_features else {}
        summary = g3ar.refine_reconstruction(reconstruction, images, sparse, lambda i: keypoints[i], options, **extra)
        assert summary.applied, summary.message
        return summary

    plain, guided = run(False), run(True)
    assert plain.guided.candidate_pairs == 0
    assert guided.guided.matched_pairs > 10 and guided.guided.failed_images == 0
    assert guided.observations > 1.3 * plain.observations, (plain.observations, guided.observations)
    # A few matches would join two keypoints of one image into a track (the track builder leaves
    # them out); a wrong guided matching would bring many. How few varies with where the first
    # round stops, not with how far it got: 8 of 809 tracks after its 17 iterations, 0 after 5,
    # 30 of 797 after 10 (first_round_iterations), 32 after 15.
    assert guided.tracks.inconsistent_tracks == 0
    assert guided.tracks.conflicting_matches <= 0.05 * guided.tracks.tracks, (guided.tracks.conflicting_matches,
                                                                               guided.tracks.tracks)
    images, reconstruction = block_collection(len(truth))
    with pytest.raises(ValueError, match="needs both features and matcher"):
        g3ar.refine_reconstruction(reconstruction, images, sparse, lambda i: keypoints[i], features=lambda i: features[i])
