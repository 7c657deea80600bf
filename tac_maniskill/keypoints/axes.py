"""Candidate axes for the controllers: world axes and object axes (paper V-A, "Axes Parameters").

Object axes come from the object state by default (``env.object_axes()``, what the paper uses);
``estimate_object_axes`` estimates them from the object's segmented point cloud instead:

* ``"pca"``: the principal axes of the 3D points (largest variance first);
* ``"gravity_pca"``: one axis is world up (the objects stand on the table), the other two are
  the principal axes of the points projected on the table plane;
* ``"gravity_minrect"`` (default): world up, and the horizontal axes of the minimum-area
  rectangle around the projected points (robust for boxes seen from one side, where the visible
  faces make an L-shaped footprint that PCA would tilt).

A principal-axes frame has no natural order or sign, so the estimate is matched to
``reference_axes`` (the reference object's axes, stored with the reference annotation): the
signed permutation (a proper rotation) that best aligns the columns with it. That is valid while
the object's yaw differs from the reference's by less than 45°, which the tasks' randomisation
keeps to. ``axes_angle_error_deg`` compares two sets of axes column by column.
"""

from __future__ import annotations

import itertools
import math

import torch

from tac_maniskill.controllers.plan import candidate_axes  # noqa: F401  (the one table of world and object axes, columns)
from tac_maniskill.keypoints.geometry import depth_to_world_points

__all__ = [
    "AXES_METHODS",
    "world_axes",
    "candidate_axes",
    "estimate_object_axes",
    "estimate_axes_from_camera",
    "align_to_reference",
    "axes_angle_error_deg",
]

AXES_METHODS = ("pca", "gravity_pca", "gravity_minrect")


def world_axes(num_envs: int, device=None) -> torch.Tensor:
    """(num_envs, 3, 3) identity: the world x, y, z axes as columns."""
    return torch.eye(3, device=device).expand(num_envs, 3, 3).clone()


def _signed_permutations() -> list[torch.Tensor]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = torch.zeros(3, 3)
            for i, (j, s) in enumerate(zip(perm, signs)):
                m[j, i] = s
            if torch.det(m) > 0:
                out.append(m)
    return out


_SIGNED_PERMS = _signed_permutations()


def align_to_reference(axes: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Reorder / flip the columns of a rotation ``axes`` (3, 3) to best match ``reference``."""
    best, score = axes, -math.inf
    for m in _SIGNED_PERMS:
        cand = axes @ m
        s = float((cand * reference).sum())
        if s > score:
            best, score = cand, s
    return best


def _right_handed(axes: torch.Tensor) -> torch.Tensor:
    if torch.det(axes) < 0:
        axes = axes.clone()
        axes[:, 2] = -axes[:, 2]
    return axes


def _min_area_rect_angle(xy: torch.Tensor, steps: int = 90) -> float:
    """Angle (rad, [0, π/2)) of the minimum-area bounding rectangle of 2D points (N, 2)."""
    xy = xy - xy.mean(0)
    angles = torch.linspace(0, math.pi / 2, steps + 1)[:-1]

    def areas(a):
        c, s = torch.cos(a), torch.sin(a)
        u = xy[:, :1] * c + xy[:, 1:] * s  # (N, A)
        v = -xy[:, :1] * s + xy[:, 1:] * c
        return (u.max(0).values - u.min(0).values) * (v.max(0).values - v.min(0).values)

    a = angles[int(areas(angles).argmin())]
    fine = a + torch.linspace(-math.pi / (2 * steps), math.pi / (2 * steps), 21)
    return float(fine[int(areas(fine).argmin())])


def estimate_object_axes(points: torch.Tensor, method: str = "gravity_minrect", reference_axes: torch.Tensor | None = None) -> torch.Tensor:
    """Object axes (3, 3) (columns, world) from the object's world points (N, 3)."""
    if method not in AXES_METHODS:
        raise ValueError(f"unknown axes method {method!r}; allowed {list(AXES_METHODS)}")
    if len(points) < 10:
        raise ValueError(f"need at least 10 object points to estimate axes, got {len(points)}")
    p = points.double()
    if method == "pca":
        q = p - p.mean(0)
        _, _, vh = torch.linalg.svd(q, full_matrices=False)
        axes = vh.T.float()
    else:
        xy = p[:, :2]
        if method == "gravity_pca":
            q = xy - xy.mean(0)
            _, _, vh = torch.linalg.svd(q, full_matrices=False)
            a = math.atan2(float(vh[0, 1]), float(vh[0, 0]))
        else:
            a = _min_area_rect_angle(xy)
        c, s = math.cos(a), math.sin(a)
        axes = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    axes = _right_handed(axes)
    if reference_axes is not None:
        axes = align_to_reference(axes, reference_axes.float())
    return axes


def estimate_axes_from_camera(cam: dict[str, torch.Tensor], method: str = "gravity_minrect", reference_axes: torch.Tensor | None = None) -> torch.Tensor:
    """Batched: the object axes (B, 3, 3) from camera images (``depth`` (B, H, W) m, ``mask``,
    ``K``, ``E`` as ``capture.render_camera`` returns them)."""
    out = []
    for i in range(len(cam["depth"])):
        pts = depth_to_world_points(cam["depth"][i].cpu(), cam["K"][i].cpu(), cam["E"][i].cpu(), cam["mask"][i].cpu())
        out.append(estimate_object_axes(pts, method, reference_axes))
    return torch.stack(out)


def axes_angle_error_deg(est: torch.Tensor, true: torch.Tensor, up_to_sign: bool = False) -> torch.Tensor:
    """Angle (degrees) between corresponding columns of (…, 3, 3) axes -> (…, 3). With
    ``up_to_sign`` the angle between the lines (ignores a flipped column)."""
    cos = (est * true).sum(-2).clamp(-1.0, 1.0)
    if up_to_sign:
        cos = cos.abs()
    return torch.rad2deg(torch.arccos(cos))
