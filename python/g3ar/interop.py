"""g3ar models to and from pycolmap, and registered images looked up by id or by name.

    import g3ar
    pipeline = g3ar.Pipeline.open("WS")
    model = pipeline.to_pycolmap()            # pycolmap.Reconstruction: cameras, images, points3D
    image = pipeline.image("DJI_0018.JPG")    # the RegisteredImage (pose, camera)
    reconstruction, images = g3ar.from_pycolmap(model)

Both directions go through the COLMAP model files that `g3ar export` writes and that COLMAP
itself reads and writes (binary in a temporary folder), so what pycolmap sees is exactly what
COLMAP's tools see in an export: one camera per distinct intrinsics, each image's 2-D points and
the point ids they observe, every 3-D point with its track and reprojection error.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Optional, Tuple, Union

from . import _core


def _pycolmap():
    try:
        import pycolmap
    except ImportError as error:  # an extra, never required
        raise ImportError("to_pycolmap / from_pycolmap need pycolmap: pip install 'g3ar[colmap]'") from error
    return pycolmap


def to_pycolmap(reconstruction: "_core.Reconstruction", images: "_core.ImageCollection", component: int = 0):
    """One component of a g3ar Reconstruction as a pycolmap.Reconstruction (ids are g3ar's + 1)."""
    pycolmap = _pycolmap()
    with tempfile.TemporaryDirectory(prefix="g3ar_pycolmap_") as folder:
        _core.export_colmap_model(Path(folder), reconstruction, images, _core.ColmapFormat.binary, component)
        return pycolmap.Reconstruction(folder)


def from_pycolmap(model) -> Tuple["_core.Reconstruction", "_core.ImageCollection"]:
    """A pycolmap.Reconstruction as (g3ar Reconstruction, ImageCollection of its image names).

    The registered images become g3ar images 0..N-1 in COLMAP's id order (one component); the
    ImageCollection holds their names (no image folder), so `image(name)` finds them; 3-D points
    become sparse points with their tracks (keypoint = the index of the 2-D point in its image).
    """
    _pycolmap()
    with tempfile.TemporaryDirectory(prefix="g3ar_pycolmap_") as folder:
        model.write_binary(folder)
        cameras, colmap_images, points = _core.read_colmap_binary_model(Path(folder))
    colmap_images = sorted(colmap_images, key=lambda image: image.image_id)
    camera_of = {camera.camera_id: camera for camera in cameras}
    infos, registered, new_id = [], [], {}
    for index, colmap_image in enumerate(colmap_images):
        info = _core.ImageInfo()
        info.name = colmap_image.name
        info.sequence_id, info.frame = 0, index  # one sequence, in COLMAP's id order
        infos.append(info)
        image = _core.RegisteredImage()
        image.image_id = index
        image.camera = camera_of[colmap_image.camera_id]
        image.cam_from_world = colmap_image.cam_from_world
        image.component = 0
        registered.append(image)
        new_id[colmap_image.image_id] = index
    reconstruction = _core.Reconstruction()
    reconstruction.images = registered
    component = _core.ReconstructionComponent()
    component.num_images = len(registered)
    reconstruction.components = [component] if registered else []
    by_id = {image.image_id: image for image in colmap_images}
    sparse_points = []
    for point in points:
        sparse = _core.SparsePoint()
        sparse.position = point.xyz
        sparse.color = point.color
        sparse.error_px = point.error
        track = []
        for image_id, point2D_idx in point.track:
            observation = _core.PointObservation()
            observation.image_id = new_id[image_id]
            observation.keypoint = point2D_idx
            observation.pixel = by_id[image_id].points2D[point2D_idx]
            track.append(observation)
        sparse.track = track
        sparse_points.append(sparse)
    reconstruction.sparse_points = sparse_points
    reconstruction.check()
    return reconstruction, _core.ImageCollection.from_images(infos, ["colmap"])


def image(reconstruction: "_core.Reconstruction", key: Union[int, str],
          images: Optional["_core.ImageCollection"] = None) -> "_core.RegisteredImage":
    """The registered image with g3ar id `key` (int) or file name `key` (str, needs `images`).

    Raises KeyError naming the image when the dataset has no such image or it was not registered.
    """
    if isinstance(key, str):
        if images is None:
            raise TypeError("looking an image up by name needs the ImageCollection (pipeline.images())")
        image_id = images.find_image(key)
        if image_id is None:
            raise KeyError(f"no image named {key!r} in the dataset")
    else:
        image_id = int(key)
    found = reconstruction.find_image(image_id)
    if found is None:
        raise KeyError(f"image {key!r} (id {image_id}) was not registered")
    return found


def _install() -> None:
    """Methods on the bound classes: Reconstruction.to_pycolmap / from_pycolmap / image, and
    Pipeline.to_pycolmap / image, which know the dataset's names."""

    def reconstruction_to_pycolmap(self, images, component: int = 0):
        return to_pycolmap(self, images, component)

    def pipeline_to_pycolmap(self, component: Optional[int] = None):
        merge = self.merge()
        return to_pycolmap(merge.reconstruction, self.images(),
                           merge.largest_component() if component is None else component)

    def pipeline_image(self, key):
        return image(self.merge().reconstruction, key, self.images())

    _core.Reconstruction.to_pycolmap = reconstruction_to_pycolmap
    _core.Reconstruction.from_pycolmap = staticmethod(from_pycolmap)
    _core.Reconstruction.image = lambda self, key, images=None: image(self, key, images)
    _core.Pipeline.to_pycolmap = pipeline_to_pycolmap
    _core.Pipeline.image = pipeline_image
