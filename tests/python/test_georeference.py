"""Georeferenced exports on a real survey (brighton_beach, DJI, 18 photos), read back by tools
other than g3ar: laspy reads the LAS and its CRS, pyproj (its own PROJ) takes the exported
camera centres back to WGS 84, where they must sit within GPS noise of the photos' EXIF fixes,
and maps the local-frame points to UTM as g3ar's LAS holds them."""
import json
import math
import os

import numpy as np
import pytest

import g3ar

laspy = pytest.importorskip("laspy")
pyproj = pytest.importorskip("pyproj")

DATASET = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data", "brighton_beach")  # conftest's brighton


def enu_to_geodetic(origin, enu):
    """ENU (metres) at origin (lat, lon, h) -> lat, lon, h through pyproj's ECEF (EPSG:4978)."""
    lat, lon = math.radians(origin[0]), math.radians(origin[1])
    to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x0 = np.array(to_ecef.transform(origin[1], origin[0], origin[2]))
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north = np.array([-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)])
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    ecef = x0 + np.asarray(enu) @ np.stack([east, north, up])
    lon_out, lat_out, h = to_ecef.transform(ecef[:, 0], ecef[:, 1], ecef[:, 2], direction="INVERSE")
    return np.asarray(lat_out), np.asarray(lon_out), np.asarray(h)


def test_las_in_utm_and_camera_centres_at_their_gps_fixes(brighton, tmp_path):
    pipeline, workspace = brighton
    las_path = pipeline.export("las", tmp_path / "brighton.las")
    reference = json.loads((workspace / "exports" / "georeference.json").read_text())
    origin = reference["origin"]
    epsg = reference["utm"]["epsg"]
    # The survey's zone, by an independent rule: 6-degree zones from 180 W.
    assert epsg == 32600 + int((origin["longitude"] + 180) // 6) + 1 == 32615
    assert reference["utm"]["fit"]["max_m"] < 0.05
    assert reference["utm"]["fit"]["cameras_max_m"] <= reference["utm"]["fit"]["max_m"]

    las = laspy.read(las_path)
    assert (las.header.version.major, las.header.version.minor) == (1, 4)
    assert las.header.point_format.id == 7
    crs = las.header.parse_crs()
    assert crs.is_compound and crs.sub_crs_list[0].to_epsg() == epsg
    assert "EGM96" in crs.sub_crs_list[1].name
    xyz = np.stack([las.x, las.y, las.z], axis=1)
    assert len(xyz) == pipeline.merge().reconstruction.num_points > 1000
    back, _, wkt = g3ar.read_las(las_path)  # g3ar's reader agrees with laspy
    np.testing.assert_allclose(back, xyz, atol=1e-9)
    assert pyproj.CRS.from_wkt(wkt) == crs

    # The same points in the local frame (PLY), taken to UTM by pyproj: what the LAS holds.
    enu, _, _ = g3ar.read_ply(pipeline.export("ply", tmp_path / "local.ply"))
    assert enu.dtype == np.float32  # the local frame keeps floats
    enu = enu.astype(np.float64)
    lat, lon, h = enu_to_geodetic((origin["latitude"], origin["longitude"], origin["height_m"]), enu)
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True)
    e, n = to_utm.transform(lon, lat)
    np.testing.assert_allclose(xyz[:, 0], e, atol=0.002)
    np.testing.assert_allclose(xyz[:, 1], n, atol=0.002)
    np.testing.assert_allclose(xyz[:, 2], h, atol=0.002)

    # Camera centres of the COLMAP model in UTM, back to WGS 84 by pyproj, against the EXIF fixes.
    model = pipeline.export(g3ar.ExportFormat.colmap_text, tmp_path / "colmap_utm", crs="utm")
    cams, imgs, _ = g3ar.read_colmap_text_model(model)
    assert len(imgs) == 18
    to_wgs84 = pyproj.Transformer.from_crs(f"EPSG:{epsg}", "EPSG:4326", always_xy=True)
    geod = pyproj.Geod(ellps="WGS84")
    horizontal, vertical = [], []
    for image in imgs:
        centre = np.asarray(image.cam_from_world.inverse().translation)
        lon_c, lat_c = to_wgs84.transform(centre[0], centre[1])
        exif = g3ar.read_image_metadata(os.path.join(DATASET, "images", image.name)).gps
        horizontal.append(geod.inv(lon_c, lat_c, exif.longitude, exif.latitude)[2])
        vertical.append(centre[2] - exif.altitude)  # both above mean sea level
    assert max(horizontal) < 3.0, horizontal  # consumer GPS: metres
    assert np.median(horizontal) < 1.0
    assert max(abs(v) for v in vertical) < 3.0, vertical
    # The ground lies below the drone in the same heights (DJI's GPSAltitude itself is tens of
    # metres off mean sea level here: the beach comes out at ~155 m, Lake Superior is at 183 m).
    lowest_camera = min(np.asarray(image.cam_from_world.inverse().translation)[2] for image in imgs)
    assert np.median(xyz[:, 2]) < lowest_camera - 20


def test_crs_choices_and_errors(brighton, tmp_path):
    pipeline, workspace = brighton
    points, _, _ = g3ar.read_ply(pipeline.export("ply", tmp_path / "utm16.ply", crs="EPSG:32616"))
    reference = json.loads((workspace / "exports" / "georeference.json").read_text())
    assert reference["export_crs"]["horizontal_epsg"] == 32616
    assert points.dtype == np.float64 and len(points) > 1000
    # Zone 16's own coordinates of the same points, from g3ar's CrsTransform and from pyproj.
    local, _, _ = g3ar.read_ply(pipeline.export("ply", tmp_path / "local.ply"))
    origin = reference["origin"]
    transform = g3ar.CrsTransform([origin["latitude"], origin["longitude"], origin["height_m"]], "EPSG:32616")
    assert transform.definition == "EPSG:32616+5773" and g3ar.utm_epsg_code(46.84, -91.99) == 32615
    np.testing.assert_allclose(transform.from_enu(local.astype(np.float64)), points, atol=1e-6)
    lat, lon, _ = enu_to_geodetic((origin["latitude"], origin["longitude"], origin["height_m"]), local.astype(float))
    e, n = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32616", always_xy=True).transform(lon, lat)
    np.testing.assert_allclose(points[:, 0], e, atol=0.002)
    np.testing.assert_allclose(points[:, 1], n, atol=0.002)
    with pytest.raises(ValueError, match="not a projected CRS"):
        pipeline.export("las", tmp_path / "x.las", crs="EPSG:4326")
    with pytest.raises(ValueError, match="does not know"):
        pipeline.export("las", tmp_path / "x.las", crs="EPSG:1")
    with pytest.raises(ValueError, match="LAS exports are georeferenced"):
        pipeline.export("las", tmp_path / "x.las", crs="enu")
    with pytest.raises(ValueError, match="local frame"):
        pipeline.export("nerfstudio", tmp_path / "t.json", crs="utm")
    assert not (tmp_path / "x.las").exists()


def test_a_survey_beyond_utm_exports_in_a_polar_crs(tmp_path):
    """At 85 S there is no UTM zone: an export in UTM says so, the others go on (georeference.json
    records why it has no utm_from_world), and a polar CRS holds the points exactly."""
    dataset = tmp_path / "polar"
    g3ar.synth.make_scene("tiny", seed=1, out=dataset, enu_origin=[-85.0, 10.0, 300.0])
    options = g3ar.PipelineOptions.preset_options("fast")
    options.mergefrom({"backbone": {"spec": "simulated"}})
    pipeline = g3ar.Pipeline(tmp_path / "ws", dataset, options)
    pipeline.run()
    with pytest.raises(ValueError, match="outside UTM"):
        pipeline.export("las", tmp_path / "utm.las")
    local, _, _ = g3ar.read_ply(pipeline.export("ply", tmp_path / "local.ply", crs="ENU"))
    reference = json.loads((tmp_path / "ws" / "exports" / "georeference.json").read_text())
    assert "outside UTM" in reference["utm"]["error"] and "utm_from_world" not in reference
    las_path = pipeline.export("las", tmp_path / "polar.las", crs="EPSG:3031")
    reference = json.loads((tmp_path / "ws" / "exports" / "georeference.json").read_text())
    assert reference["export_crs"]["horizontal_epsg"] == 3031
    las = laspy.read(las_path)
    assert las.header.parse_crs().sub_crs_list[0].to_epsg() == 3031
    origin = reference["origin"]
    lat, lon, h = enu_to_geodetic((origin["latitude"], origin["longitude"], origin["height_m"]),
                                  local.astype(np.float64))
    assert abs(np.median(lat) + 85.0) < 0.01
    x, y = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3031", always_xy=True).transform(lon, lat)
    np.testing.assert_allclose(las.x, x, atol=0.002)
    np.testing.assert_allclose(las.y, y, atol=0.002)
    np.testing.assert_allclose(las.z, h, atol=0.002)
