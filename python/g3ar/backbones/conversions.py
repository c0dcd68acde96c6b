"""Conversions from each model family's raw outputs to the g3ar backbone contract.

Written once, used by both routes: the export wrappers (``g3ar.export``) script them into the
TorchScript file the C++ backbone loads, and the Python backbones (``g3ar.backbones``) call them
directly. Every function is TorchScript-compatible and works on one chunk (no batch dimension).

The contract (docs/backbones.md): ``cam_from_world`` [S, 3, 4] world-to-camera in the chunk frame,
``intrinsics`` [S, 3, 3] in model pixels, ``depth`` [S, H, W] z along the optical axis,
``confidence`` [S, H, W] raw, optional ``points`` [S, H, W, 3] in the chunk frame.
"""
from typing import Dict

import torch

IMAGENET_MEAN = (0.485, 0.456, 0.406)  # as da3_normalize applies them
IMAGENET_STD = (0.229, 0.224, 0.225)


def quaternion_xyzw_to_rotation(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices [..., 3, 3] from unit quaternions [..., 4] stored x, y, z, w (scalar last)."""
    q = q / (q * q).sum(-1, keepdim=True).sqrt()
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    shape = list(q.shape[:-1]) + [3, 3]
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(shape)


def vggt_to_contract(pose_enc: torch.Tensor, depth: torch.Tensor, depth_conf: torch.Tensor,
                     height: int, width: int) -> Dict[str, torch.Tensor]:
    """VGGT: ``pose_enc`` [S, 9] = t (3), quaternion xyzw (4), fov_h, fov_w (radians), with
    [R | t] world-to-camera and frame 0 the world; ``depth`` [S, H, W, 1]; ``depth_conf``
    [S, H, W] (1 + exp). K: fx = (W / 2) / tan(fov_w / 2), fy = (H / 2) / tan(fov_h / 2),
    cx = W / 2, cy = H / 2 (half-pixel centres)."""
    s = pose_enc.shape[0]
    rotation = quaternion_xyzw_to_rotation(pose_enc[:, 3:7])
    cam_from_world = torch.cat([rotation, pose_enc[:, :3].unsqueeze(-1)], dim=2)
    fy = (height / 2.0) / torch.tan(pose_enc[:, 7] / 2.0)
    fx = (width / 2.0) / torch.tan(pose_enc[:, 8] / 2.0)
    intrinsics = torch.zeros(s, 3, 3, dtype=pose_enc.dtype, device=pose_enc.device)
    intrinsics[:, 0, 0] = fx
    intrinsics[:, 1, 1] = fy
    intrinsics[:, 0, 2] = width / 2.0
    intrinsics[:, 1, 2] = height / 2.0
    intrinsics[:, 2, 2] = 1.0
    if depth.dim() == 4:
        depth = depth[..., 0]
    return {"cam_from_world": cam_from_world, "intrinsics": intrinsics, "depth": depth,
            "confidence": depth_conf}


def invert_rigid(transform: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms [..., 4, 4] (or [..., 3, 4]), returned as [..., 4, 4]."""
    rotation = transform[..., :3, :3]
    translation = transform[..., :3, 3:]
    inverse = torch.zeros(list(transform.shape[:-2]) + [4, 4], dtype=transform.dtype, device=transform.device)
    inverse[..., :3, :3] = rotation.transpose(-1, -2)
    inverse[..., :3, 3:] = -rotation.transpose(-1, -2) @ translation
    inverse[..., 3, 3] = 1.0
    return inverse


def intrinsics_from_local_points(local_points: torch.Tensor) -> torch.Tensor:
    """K [S, 3, 3] by least squares from camera-frame points [S, H, W, 3] on the integer pixel
    grid (u = fx x / z + cx, v = fy y / z + cy, pixel centres at 0 .. W-1), points with z > 0."""
    s, h, w = local_points.shape[0], local_points.shape[1], local_points.shape[2]
    v_grid, u_grid = torch.meshgrid(torch.arange(h, dtype=local_points.dtype, device=local_points.device),
                                    torch.arange(w, dtype=local_points.dtype, device=local_points.device),
                                    indexing="ij")
    intrinsics = torch.zeros(s, 3, 3, dtype=local_points.dtype, device=local_points.device)
    for k in range(s):
        z = local_points[k, :, :, 2]
        valid = z > 0
        a = local_points[k, :, :, 0][valid] / z[valid]
        b = local_points[k, :, :, 1][valid] / z[valid]
        ones = torch.ones_like(a)
        fx_cx = torch.linalg.lstsq(torch.stack([a, ones], 1), u_grid[valid].unsqueeze(1)).solution[:, 0]
        fy_cy = torch.linalg.lstsq(torch.stack([b, ones], 1), v_grid[valid].unsqueeze(1)).solution[:, 0]
        intrinsics[k, 0, 0] = fx_cx[0]
        intrinsics[k, 0, 2] = fx_cx[1]
        intrinsics[k, 1, 1] = fy_cy[0]
        intrinsics[k, 1, 2] = fy_cy[1]
        intrinsics[k, 2, 2] = 1.0
    return intrinsics


def pi3_to_contract(camera_poses: torch.Tensor, local_points: torch.Tensor,
                    conf: torch.Tensor) -> Dict[str, torch.Tensor]:
    """Pi3: ``camera_poses`` [N, 4, 4] camera-to-world (no reference view); ``local_points``
    [N, H, W, 3] in the camera frame; ``conf`` [N, H, W, 1] logits. The chunk frame is view 0's
    camera (for determinism); depth = local z; confidence = sigmoid(logits); K recovered by least
    squares on the integer pixel grid."""
    world_from_first = camera_poses[0]
    cam_from_world = invert_rigid(camera_poses) @ world_from_first  # cam_from_first
    if conf.dim() == 4:
        conf = conf[..., 0]
    return {"cam_from_world": cam_from_world[:, :3, :], "intrinsics": intrinsics_from_local_points(local_points),
            "depth": local_points[..., 2], "confidence": torch.sigmoid(conf)}


def da3_normalize(images: torch.Tensor) -> torch.Tensor:
    """ImageNet normalisation of [..., 3, H, W] images in [0, 1], applied outside the DA3 network."""
    mean = torch.tensor([0.485, 0.456, 0.406], dtype=images.dtype, device=images.device).reshape(3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225], dtype=images.dtype, device=images.device).reshape(3, 1, 1)
    return (images - mean) / std


def da3_to_contract(extrinsics: torch.Tensor, intrinsics: torch.Tensor, depth: torch.Tensor,
                    depth_conf: torch.Tensor) -> Dict[str, torch.Tensor]:
    """DA3 (``model.forward`` outputs without the batch dimension, reference view "first"):
    ``extrinsics`` [N, 3, 4] world-to-camera, ``intrinsics`` [N, 3, 3] in processed pixels,
    ``depth`` [N, H, W], ``depth_conf`` [N, H, W] (1 + exp)."""
    return {"cam_from_world": extrinsics[:, :3, :], "intrinsics": intrinsics, "depth": depth,
            "confidence": depth_conf}
