"""Camera geometry for keypoints: back-projection, projection and multi-view correspondences.

Conventions (those of ManiSkill's ``sensor_param``, checked against the renderer's position
texture):

* ``K`` is the 3x3 OpenCV intrinsic matrix (``intrinsic_cv``); ``E`` the 3x4 (or 4x4) OpenCV
  extrinsic matrix (``extrinsic_cv``), world -> camera, camera x right, y down, z forward.
* A pixel is indexed ``(row, col)`` in an image array and written ``(u, v) = (col, row)`` as a
  pixel *index*; in the continuous image coordinates that ``K`` acts on, pixel ``(u, v)``
  covers ``[u, u+1) x [v, v+1)`` and its centre is ``(u + 0.5, v + 0.5)`` (SAPIEN puts the
  principal point of a W-wide image at W/2).
* Depth is metres along the camera z axis; a depth <= 0 or beyond ``max_depth`` is invalid.

Every function takes torch tensors (numpy arrays are converted) and works on one image;
batched callers loop or use ``torch.vmap``-free indexing themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = [
    "PIXEL_CENTER",
    "DEFAULT_DEPTH_TOLERANCE",
    "as_tensor",
    "depth_to_metres",
    "pixel_centres",
    "backproject",
    "project",
    "world_to_camera",
    "camera_to_world",
    "lift_pixels",
    "depth_to_world_points",
    "Correspondences",
    "find_correspondences",
]

PIXEL_CENTER = 0.5  #: offset from a pixel index to its centre in ``K``'s coordinates
DEFAULT_DEPTH_TOLERANCE = 0.006  #: m, |rendered depth - reprojected depth| accepted as visible
DEFAULT_MAX_DEPTH = 5.0  #: m, farther depth counts as "no surface" (sky, far floor)


def as_tensor(x, dtype=torch.float32) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(dtype)
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def depth_to_metres(depth) -> torch.Tensor:
    """ManiSkill depth (int16 millimetres, shape (..., H, W, 1) or (..., H, W)) -> float metres
    (..., H, W). Float input is taken to be metres already."""
    d = depth if isinstance(depth, torch.Tensor) else torch.as_tensor(np.asarray(depth))
    if d.shape[-1] == 1 and d.dim() >= 3:
        d = d[..., 0]
    if not d.is_floating_point():
        return d.to(torch.float32) / 1000.0
    return d.to(torch.float32)


def pixel_centres(pixels: torch.Tensor) -> torch.Tensor:
    """Integer pixel indices (N, 2) as (u, v) -> continuous image coordinates of their centres."""
    return pixels.to(torch.float32) + PIXEL_CENTER


def _rt(E) -> tuple[torch.Tensor, torch.Tensor]:
    E = as_tensor(E)
    return E[:3, :3], E[:3, 3]


def backproject(uv: torch.Tensor, z: torch.Tensor, K) -> torch.Tensor:
    """Continuous image points (N, 2) with depths (N,) -> camera-frame points (N, 3):
    ``z · K⁻¹ [u, v, 1]ᵀ``."""
    K = as_tensor(K)
    uv1 = torch.cat([uv.to(torch.float32), torch.ones_like(uv[:, :1], dtype=torch.float32)], dim=1)
    rays = uv1 @ torch.linalg.inv(K).T
    return rays * z.to(torch.float32)[:, None]


def project(points_cam: torch.Tensor, K) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame points (N, 3) -> (continuous image points (N, 2), depths z (N,))."""
    K = as_tensor(K)
    z = points_cam[:, 2]
    h = points_cam @ K.T
    uv = h[:, :2] / z.clamp_min(1e-9)[:, None]
    return uv, z


def world_to_camera(points: torch.Tensor, E) -> torch.Tensor:
    R, t = _rt(E)
    return points.to(torch.float32) @ R.T + t


def camera_to_world(points: torch.Tensor, E) -> torch.Tensor:
    R, t = _rt(E)
    return (points.to(torch.float32) - t) @ R


def lift_pixels(pixels: torch.Tensor, depth: torch.Tensor, K, E) -> torch.Tensor:
    """Integer pixels (N, 2) (u, v) of a depth image (H, W) metres -> world points (N, 3)
    (NaN where the depth is invalid)."""
    pixels = pixels.long()
    z = depth[pixels[:, 1], pixels[:, 0]]
    pts = camera_to_world(backproject(pixel_centres(pixels), z, K), E)
    bad = ~((z > 0) & (z < DEFAULT_MAX_DEPTH) & torch.isfinite(z))
    return torch.where(bad[:, None], torch.full_like(pts, float("nan")), pts)


def depth_to_world_points(depth: torch.Tensor, K, E, mask: torch.Tensor | None = None) -> torch.Tensor:
    """All valid pixels of a depth image (H, W) m (optionally only where ``mask``) -> world points (M, 3)."""
    valid = (depth > 0) & (depth < DEFAULT_MAX_DEPTH) & torch.isfinite(depth)
    if mask is not None:
        valid &= mask.bool()
    rows, cols = torch.nonzero(valid, as_tuple=True)
    pix = torch.stack([cols, rows], dim=1)
    return camera_to_world(backproject(pixel_centres(pix), depth[rows, cols], K), E)


@dataclass
class Correspondences:
    """Pixels of image a and where they land in image b. ``valid``: in front of camera b, on
    image b, and visible there (not occluded, depth agrees within the tolerance)."""

    pixels_a: torch.Tensor  #: (N, 2) long, (u, v)
    pixels_b: torch.Tensor  #: (N, 2) long, (u, v); meaningless where not valid
    valid: torch.Tensor  #: (N,) bool
    off_image: torch.Tensor  #: (N,) bool, projects outside image b (or behind camera b)
    occluded: torch.Tensor  #: (N,) bool, on image b but hidden (or the depth disagrees)
    no_depth: torch.Tensor  #: (N,) bool, invalid depth in image a

    def matches(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The valid pairs only: (pixels_a (M, 2), pixels_b (M, 2))."""
        return self.pixels_a[self.valid], self.pixels_b[self.valid]


def find_correspondences(
    pixels_a: torch.Tensor,
    depth_a: torch.Tensor,
    K_a,
    E_a,
    depth_b: torch.Tensor,
    K_b,
    E_b,
    depth_tolerance: float = DEFAULT_DEPTH_TOLERANCE,
    relative_tolerance: float = 0.01,
    max_depth: float = DEFAULT_MAX_DEPTH,
) -> Correspondences:
    """Where the surface seen at ``pixels_a`` (N, 2) (u, v) in view a appears in view b.

    Back-project each pixel centre with its depth (K_a⁻¹), move it from camera a to the world
    (E_a⁻¹) and into camera b (E_b), project it (K_b), and keep it when it lands on image b in
    front of the camera and image b's depth at that pixel agrees with the point's depth within
    ``depth_tolerance + relative_tolerance · z`` (otherwise something else is in front: occluded,
    or the point fell off a depth edge). Depths are metres (H, W)."""
    pixels_a = pixels_a.long()
    H_b, W_b = depth_b.shape
    z_a = depth_a[pixels_a[:, 1], pixels_a[:, 0]].to(torch.float32)
    no_depth = ~((z_a > 0) & (z_a < max_depth) & torch.isfinite(z_a))
    world = camera_to_world(backproject(pixel_centres(pixels_a), torch.where(no_depth, torch.ones_like(z_a), z_a), K_a), E_a)
    cam_b = world_to_camera(world, E_b)
    uv_b, z_b = project(cam_b, K_b)
    pix_b = torch.floor(uv_b).long()
    off = (z_b <= 1e-6) | (pix_b[:, 0] < 0) | (pix_b[:, 0] >= W_b) | (pix_b[:, 1] < 0) | (pix_b[:, 1] >= H_b) | ~torch.isfinite(uv_b).all(1)
    off &= ~no_depth
    pix_b = torch.stack([pix_b[:, 0].clamp(0, W_b - 1), pix_b[:, 1].clamp(0, H_b - 1)], dim=1)
    seen = depth_b[pix_b[:, 1], pix_b[:, 0]].to(torch.float32)
    tol = depth_tolerance + relative_tolerance * z_b.abs()
    occluded = ~off & ~no_depth & ~(((seen - z_b).abs() <= tol) & (seen > 0) & (seen < max_depth))
    valid = ~no_depth & ~off & ~occluded
    return Correspondences(pixels_a, pix_b, valid, off, occluded, no_depth)
