"""PNG contact sheets of generated objects (matplotlib, Agg canvas; no display needed).

Each object is drawn in its object frame (the frame of its root link: the box, block or door
frame; x away from the robot, z up, metres) with every link placed at its rest pose and the
semantic keypoints as numbered red dots, keyed by name in the subplot's corner. Axes are
equally scaled; the (orthographic) view looks from the robot side (-x).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import trimesh
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from tac_maniskill.assets import generate
from tac_maniskill.assets.button import button_joint_origin
from tac_maniskill.assets.door import handle_pivot
from tac_maniskill.assets.shapes import ObjectGeometry, link_to_trimesh
from tac_maniskill.assets.specs import BlockSpec, ButtonSpec, DoorSpec

Spec = ButtonSpec | BlockSpec | DoorSpec
#: Per object: link name -> its rest pose in the object frame, a position (3,) in m or a 4x4 transform.
RestPoses = Mapping[str, np.ndarray | Sequence[float]]

#: unit direction toward the light, object frame: from above, the robot side and a little from -y
LIGHT = np.array([-0.5, -0.3, 1.0]) / np.linalg.norm([-0.5, -0.3, 1.0])
ELEV, AZIM = 22.0, -145.0  #: view direction (deg), from the robot side and a little from -y


def link_origins(spec: Spec) -> dict[str, np.ndarray]:
    """Rest position (m) of every link's frame in the object frame; at rest no link is rotated.

    Door: ``frame`` and ``door`` share the door frame, ``handle`` sits at the handle pivot.
    Button: ``box`` is the object frame, ``button`` sits on the box top at its joint origin.
    """
    zero = np.zeros(3)
    if isinstance(spec, DoorSpec):
        return {"frame": zero, "door": zero.copy(), "handle": handle_pivot(spec)}
    if isinstance(spec, ButtonSpec):
        return {"box": zero, "button": button_joint_origin(spec)}
    if isinstance(spec, BlockSpec):
        return {"block": zero}
    raise TypeError(f"no link layout for {type(spec).__name__}")


def _as_transform(pose) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape == (4, 4):
        return pose
    if pose.shape == (3,):
        t = np.eye(4)
        t[:3, 3] = pose
        return t
    raise ValueError(f"a rest pose must be a position (3,) or a 4x4 transform, got shape {pose.shape}")


def _link_transforms(spec: Spec, geometry: ObjectGeometry, overrides: RestPoses | None) -> dict[str, np.ndarray]:
    poses = {**link_origins(spec), **(overrides or {})}
    missing = sorted(set(geometry.links) - set(poses))
    if missing:
        raise ValueError(f"no rest pose for links {missing} of the {spec.kind}; pass them in rest_poses")
    return {name: _as_transform(poses[name]) for name in geometry.links}


def _view_direction() -> np.ndarray:
    e, a = np.deg2rad(ELEV), np.deg2rad(AZIM)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def draw_object(ax, geometry: ObjectGeometry, transforms: Mapping[str, np.ndarray], links: Sequence[str] | None = None) -> None:
    """Draw the links (shaded, in their colours) and the numbered keypoints of one object on a
    3D axes, with a key of the keypoint names in the corner. ``links`` limits the drawing (and
    the axes' extent) to those links and their keypoints (default: every link)."""
    ax.computed_zorder = False  # keep the keypoints on top of the meshes
    ax.set_proj_type("ortho")
    toward_camera = _view_direction()
    if links is not None:
        unknown = sorted(set(links) - set(geometry.links))
        if unknown:
            raise ValueError(f"no links {unknown} to draw; the object has {sorted(geometry.links)}")
        geometry = ObjectGeometry(
            {name: geometry.links[name] for name in links},
            {k: v for k, v in geometry.keypoints.items() if v[0] in links},
            geometry.axes_link,
        )
    meshes = []
    for name, link in geometry.links.items():
        mesh = link_to_trimesh(link)
        mesh.apply_transform(transforms[name])
        meshes.append((mesh, link.color))
    lo = np.min([m.bounds[0] for m, _ in meshes], axis=0)
    hi = np.max([m.bounds[1] for m, _ in meshes], axis=0)
    size = float(np.max(hi - lo))
    for mesh, color in meshes:
        # matplotlib sorts whole triangles by depth (painter's algorithm): drop the faces turned
        # away from the camera and split large ones so that the sorting stays right
        front = mesh.triangles[mesh.triangles_cross @ toward_camera > 0].reshape(-1, 3)
        vertices, faces = trimesh.remesh.subdivide_to_size(front, np.arange(len(front)).reshape(-1, 3), size / 10)
        triangles = vertices[faces]
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        shade = 0.35 + 0.65 * np.clip(normals @ LIGHT, 0.0, 1.0)
        polys = Poly3DCollection(triangles, facecolors=np.asarray(color[:3]) * shade[:, None], zorder=1)
        polys.set_linewidth(0)
        polys.set_antialiased(False)  # antialiased edges leave light seams between the triangles
        ax.add_collection3d(polys)
    key = []
    for k, (name, (link, point)) in enumerate(geometry.keypoints.items()):
        p = transforms[link][:3, :3] @ np.asarray(point) + transforms[link][:3, 3]
        ax.scatter(*p, color="red", s=8, depthshade=False, zorder=10)
        ax.text(*p, f" {k}", fontsize=5, color="darkred", zorder=11)
        key.append(f"{k} {name}")
    ax.text2D(0.0, 0.98, "\n".join(key), transform=ax.transAxes, fontsize=4.5, color="darkred", va="top")
    pad = 0.03 * size
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)  # equal scaling: box sides proportional to the extents in m
    ax.view_init(elev=ELEV, azim=AZIM)
    ax.locator_params(nbins=4)
    ax.tick_params(labelsize=4.5, pad=0)
    for axis, label in zip((ax.xaxis, ax.yaxis, ax.zaxis), "xyz"):
        axis.set_label_text(f"{label} [m]", fontsize=5)
        axis.labelpad = -6


def render_preview(
    objects: Sequence[Spec | tuple[Spec, ObjectGeometry]],
    titles: Sequence[str] | None,
    path: str | Path,
    rest_poses: Sequence[RestPoses | None] | None = None,
    ncols: int = 5,
    dpi: int = 160,
    links: Sequence[str] | None = None,
) -> Path:
    """Write a contact sheet, one 3D subplot per object, to ``path`` (PNG) and return the path.

    ``objects`` are specs, or (spec, geometry) pairs when the geometry is already generated; the
    spec places the links (``link_origins``). ``rest_poses`` optionally overrides, per object,
    the pose of some links in the object frame. ``titles`` default to the spec kind and hash.
    ``links`` draws only those links (e.g. ``("handle",)`` to see door handles up close).
    """
    pairs = [o if isinstance(o, tuple) else (o, generate(o)) for o in objects]
    n = len(pairs)
    if n == 0:
        raise ValueError("render_preview needs at least one object")
    titles = list(titles) if titles is not None else [f"{s.kind} {s.spec_hash()[:8]}" for s, _ in pairs]
    rest_poses = list(rest_poses) if rest_poses is not None else [None] * n
    if len(titles) != n or len(rest_poses) != n:
        raise ValueError(f"got {n} objects but {len(titles)} titles and {len(rest_poses)} rest_poses")
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    cell = 2.6  # subplot size, inches
    fig = Figure(figsize=(cell * ncols, cell * nrows))
    FigureCanvasAgg(fig)
    for k, ((spec, geometry), title, overrides) in enumerate(zip(pairs, titles, rest_poses)):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        draw_object(ax, geometry, _link_transforms(spec, geometry, overrides), links)
        ax.set_title(title, fontsize=7)
    height = cell * nrows
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.05 / height, top=1 - 0.2 / height, wspace=0.05, hspace=0.15)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
