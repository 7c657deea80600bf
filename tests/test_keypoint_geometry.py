"""Back-projection, projection and multi-view correspondences on synthetic geometry with known
camera transforms (ray-cast depth images of a ground plane and a floating occluder)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tac_maniskill.keypoints import geometry as G
from tac_maniskill.keypoints.axes import align_to_reference, axes_angle_error_deg, estimate_object_axes

H = W = 64
K = torch.tensor([[60.0, 0.0, W / 2], [0.0, 60.0, H / 2], [0.0, 0.0, 1.0]])


def look_at_extrinsic(eye, target, up=(0.0, 0.0, 1.0)) -> torch.Tensor:
    """OpenCV world->camera 3x4 for a camera at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world
    t = -R @ eye
    return torch.tensor(np.concatenate([R, t[:, None]], 1), dtype=torch.float32)


def render_depth(E: torch.Tensor, occluder: tuple[float, float, float, float] | None = None) -> torch.Tensor:
    """Depth (H, W) of the plane z = 0 (|x|, |y| < 0.5) and optionally a horizontal square
    occluder (cx, cy, cz, half side) seen by camera E; 0 where nothing is hit."""
    R, t = E[:, :3].double(), E[:, 3].double()
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    rays_cam = torch.stack([(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], torch.ones_like(u)], -1)  # z = 1
    origin = -R.T @ t
    dirs = rays_cam @ R  # world directions (unnormalised, camera-z component 1)
    depth = torch.zeros(H, W, dtype=torch.float64)

    def hit_plane(z0, half, cx=0.0, cy=0.0):
        s = (z0 - origin[2]) / dirs[..., 2]
        p = origin + s[..., None] * dirs
        ok = (s > 0) & ((p[..., 0] - cx).abs() < half) & ((p[..., 1] - cy).abs() < half)
        return torch.where(ok, s, torch.full_like(s, math.inf))

    s = hit_plane(0.0, 0.5)
    if occluder is not None:
        cx, cy, cz, half = occluder
        s = torch.minimum(s, hit_plane(cz, half, cx, cy))
    depth = torch.where(torch.isfinite(s), s, torch.zeros_like(s))  # along camera z: rays have z = 1
    return depth.float()


def test_backproject_project_roundtrip():
    pix = torch.tensor([[0, 0], [10, 20], [63, 63], [32, 32]])
    z = torch.tensor([0.5, 1.0, 2.0, 0.7])
    pts = G.backproject(G.pixel_centres(pix), z, K)
    uv, zz = G.project(pts, K)
    assert torch.allclose(zz, z)
    assert torch.equal(torch.floor(uv).long(), pix)
    # the principal point's pixel centre is on the optical axis
    centre = G.backproject(torch.tensor([[W / 2, H / 2]]), torch.tensor([1.0]), K)
    assert torch.allclose(centre, torch.tensor([[0.0, 0.0, 1.0]]))


def test_world_camera_transforms_inverse():
    E = look_at_extrinsic([0.3, -0.8, 0.6], [0.0, 0.0, 0.0])
    p = torch.randn(20, 3)
    assert torch.allclose(G.camera_to_world(G.world_to_camera(p, E), E), p, atol=1e-5)
    # the target is on the optical axis, in front
    c = G.world_to_camera(torch.zeros(1, 3), E)
    assert c[0, 2] > 0 and c[0, :2].abs().max() < 1e-5


def test_lift_pixels_recovers_plane_points():
    E = look_at_extrinsic([0.2, -0.6, 0.8], [0.0, 0.0, 0.0])
    depth = render_depth(E)
    pts = G.depth_to_world_points(depth, K, E)
    assert len(pts) > 0.5 * H * W
    assert pts[:, 2].abs().max() < 1e-4  # on the plane z = 0
    bad = G.lift_pixels(torch.tensor([[0, 0]]), torch.zeros(H, W), K, E)
    assert torch.isnan(bad).all()


def test_correspondences_match_known_transform():
    E_a = look_at_extrinsic([0.0, -0.7, 0.7], [0.0, 0.0, 0.0])
    E_b = look_at_extrinsic([0.5, -0.4, 0.6], [0.05, 0.02, 0.0])
    d_a, d_b = render_depth(E_a), render_depth(E_b)
    v, u = torch.nonzero(d_a > 0, as_tuple=True)
    pix_a = torch.stack([u, v], 1)
    c = G.find_correspondences(pix_a, d_a, K, E_a, d_b, K, E_b)
    assert c.valid.float().mean() > 0.3
    pa, pb = c.matches()
    # ground truth: world point of each pixel of a, projected into b analytically
    world = G.camera_to_world(G.backproject(G.pixel_centres(pa), d_a[pa[:, 1], pa[:, 0]], K), E_a)
    uv_b, _ = G.project(G.world_to_camera(world, E_b), K)
    assert torch.equal(torch.floor(uv_b).long(), pb)
    # and the pixel of b sees (almost) the same world point
    z_b = d_b[pb[:, 1], pb[:, 0]]
    world_b = G.camera_to_world(G.backproject(G.pixel_centres(pb), z_b, K), E_b)
    pixel_size = z_b / K[0, 0]
    assert ((world_b - world).norm(dim=1) / pixel_size).max() < 3.0  # within the pixel's (slanted) footprint
    # identity transform: every pixel maps to itself
    c_same = G.find_correspondences(pix_a, d_a, K, E_a, d_a, K, E_a)
    assert c_same.valid.all() and torch.equal(c_same.pixels_b, pix_a)


def test_correspondences_reject_off_image_and_occluded():
    E_a = look_at_extrinsic([0.0, -0.01, 1.2], [0.0, 0.0, 0.0])  # from above: sees the whole plane
    E_b = look_at_extrinsic([0.6, 0.0, 0.5], [0.25, 0.0, 0.0])  # sees only part of it
    occ = (0.3, 0.0, 0.15, 0.08)  # a square between camera b and the plane
    d_a = render_depth(E_a)
    d_b = render_depth(E_b, occluder=occ)
    d_b_free = render_depth(E_b)
    v, u = torch.nonzero(d_a > 0, as_tuple=True)
    pix_a = torch.stack([u, v], 1)
    c = G.find_correspondences(pix_a, d_a, K, E_a, d_b, K, E_b)
    free = G.find_correspondences(pix_a, d_a, K, E_a, d_b_free, K, E_b)
    assert c.off_image.sum() > 0 and torch.equal(c.off_image, free.off_image)
    assert c.occluded.sum() > 20 and free.occluded.sum() == 0
    # every rejected-as-occluded point is indeed behind the occluder from camera b
    world = G.camera_to_world(G.backproject(G.pixel_centres(pix_a[c.occluded]), d_a[pix_a[c.occluded][:, 1], pix_a[c.occluded][:, 0]], K), E_a)
    eye_b = -E_b[:, :3].T @ E_b[:, 3]
    s = (occ[2] - eye_b[2]) / (world[:, 2] - eye_b[2])
    cross = eye_b + s[:, None] * (world - eye_b)
    inside = ((cross[:, 0] - occ[0]).abs() < occ[3] + 0.01) & ((cross[:, 1] - occ[1]).abs() < occ[3] + 0.01)
    assert inside.float().mean() > 0.95
    # valid = not off, not occluded, with depth
    assert torch.equal(c.valid, ~c.off_image & ~c.occluded & ~c.no_depth)
    # pixels without depth in a are flagged as such
    nd = G.find_correspondences(torch.tensor([[0, 0]]), torch.zeros(H, W), K, E_a, d_b, K, E_b)
    assert nd.no_depth.all() and not nd.valid.any()


def test_depth_to_metres_units():
    mm = torch.tensor([[[1000], [250]]], dtype=torch.int16)
    assert torch.allclose(G.depth_to_metres(mm), torch.tensor([[1.0, 0.25]]))
    m = torch.tensor([[0.5, 1.5]])
    assert torch.equal(G.depth_to_metres(m), m)


def _box_points(size, yaw, faces_only: bool, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * size
    if faces_only:  # the three faces a camera in front of the box's -x, -y corner sees
        face = rng.integers(3, size=n)
        pts[face == 0, 2] = size[2] / 2
        pts[face == 1, 0] = -size[0] / 2
        pts[face == 2, 1] = -size[1] / 2
    R = torch.tensor([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]], dtype=torch.float32)
    return torch.tensor(pts, dtype=torch.float32) @ R.T + torch.tensor([0.1, 0.0, 0.025]), R


@pytest.mark.parametrize("method", ["pca", "gravity_pca", "gravity_minrect"])
def test_axes_estimate_full_box(method):
    """Points filling a yawed box: every method recovers its axes (order and sign from the
    reference axes)."""
    world, R = _box_points(np.array([0.14, 0.08, 0.05]), math.radians(20.0), faces_only=False, n=20000)
    est = estimate_object_axes(world, method, reference_axes=torch.eye(3))
    assert torch.det(est) > 0
    assert axes_angle_error_deg(est[None], R[None])[0].max() < 3.0


def test_axes_estimate_partial_box_minrect():
    """Only three faces visible (one view): the minimum-area rectangle still finds the yaw,
    principal axes of the partial cloud tilt (that is why gravity_minrect is the default)."""
    world, R = _box_points(np.array([0.14, 0.08, 0.05]), math.radians(20.0), faces_only=True)
    err = {m: axes_angle_error_deg(estimate_object_axes(world, m, torch.eye(3))[None], R[None])[0].max() for m in ("pca", "gravity_minrect")}
    assert err["gravity_minrect"] < 2.0
    assert err["pca"] > err["gravity_minrect"]


def test_align_to_reference_signed_permutation():
    R = torch.tensor([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns shuffled / flipped identity
    out = align_to_reference(R, torch.eye(3))
    assert torch.allclose(out, torch.eye(3))
