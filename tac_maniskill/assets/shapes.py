"""Geometry produced by the generators: per-link lists of primitive or mesh shapes, semantic
keypoints and object axes, independent of the simulator.

Primitive shapes (box, cylinder, sphere) become exact PhysX primitives. A ``MeshShape`` is a
watertight, possibly non-convex mesh: its collision comes from convex hulls computed once by
coacd and cached on disk (``tac_maniskill.assets.hulls``). Poses are (position, wxyz quaternion)
in the link frame, metres. SAPIEN's cylinder axis is the local x axis, and so is ours.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
#: Rotations that turn the local x axis (SAPIEN's cylinder axis) onto y or z.
X_TO_Y: Quat = (float(np.cos(np.pi / 4)), 0.0, 0.0, float(np.sin(np.pi / 4)))
X_TO_Z: Quat = (float(np.cos(np.pi / 4)), 0.0, float(-np.sin(np.pi / 4)), 0.0)


@dataclass(frozen=True)
class BoxShape:
    half_size: Vec3
    pos: Vec3 = (0.0, 0.0, 0.0)
    quat: Quat = IDENTITY


@dataclass(frozen=True)
class CylinderShape:
    radius: float
    half_length: float  #: along the shape's local x axis
    pos: Vec3 = (0.0, 0.0, 0.0)
    quat: Quat = IDENTITY


@dataclass(frozen=True)
class SphereShape:
    radius: float
    pos: Vec3 = (0.0, 0.0, 0.0)
    #: icosphere subdivisions of its triangle mesh (meshes, previews; 2: 320 faces, 4: 5120);
    #: the collision is an exact sphere whatever this is
    visual_subdivisions: int = 2


@dataclass(frozen=True, eq=False)
class MeshShape:
    """A watertight mesh in the link frame; ``key`` names it in the hull cache."""

    mesh: trimesh.Trimesh
    key: str


Shape = BoxShape | CylinderShape | SphereShape | MeshShape


@dataclass
class LinkGeometry:
    shapes: list[Shape]
    color: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)


@dataclass
class ObjectGeometry:
    """What a generator returns.

    ``links`` maps link names to geometry. ``keypoints`` maps semantic point names to
    (link name, point in that link's frame). ``axes_link`` names the link whose frame gives the
    object axes (its rotation columns, in the world frame, are the candidate object axes).
    """

    links: dict[str, LinkGeometry]
    keypoints: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    axes_link: str = ""


def _quat_matrix(quat: Quat) -> np.ndarray:
    w, x, y, z = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(pos: Vec3, quat: Quat) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _quat_matrix(quat)
    t[:3, 3] = pos
    return t


def shape_to_trimesh(shape: Shape) -> trimesh.Trimesh:
    """A watertight triangle mesh of the shape, in the link frame."""
    if isinstance(shape, BoxShape):
        return trimesh.creation.box(extents=2 * np.asarray(shape.half_size), transform=_transform(shape.pos, shape.quat))
    if isinstance(shape, CylinderShape):
        # trimesh cylinders run along z; ours along x
        m = trimesh.creation.cylinder(radius=shape.radius, height=2 * shape.half_length, sections=32)
        m.apply_transform(_transform((0, 0, 0), X_TO_Z).T)  # z -> x (inverse of x -> z)
        m.apply_transform(_transform(shape.pos, shape.quat))
        return m
    if isinstance(shape, SphereShape):
        m = trimesh.creation.icosphere(subdivisions=shape.visual_subdivisions, radius=shape.radius)
        m.apply_translation(shape.pos)
        return m
    if isinstance(shape, MeshShape):
        return shape.mesh.copy()
    raise TypeError(f"unknown shape {shape!r}")


def link_to_trimesh(link: LinkGeometry) -> trimesh.Trimesh:
    """All shapes of a link as one (not necessarily watertight) mesh, for previews."""
    return trimesh.util.concatenate([shape_to_trimesh(s) for s in link.shapes])
