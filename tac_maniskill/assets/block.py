"""Block for tumbling: one cuboid link (see ``BlockSpec``), frame at its centre. A chamfered
block is a convex mesh (its edges cut at 45 degrees; one hull, no coacd).

Ten semantic keypoints, spread over 80% of the block's width: five near the top edge that faces
the robot (on the near, -x, face, ``NEAR_EDGE_DROP`` below the top edge, where a push tips the
block rather than sliding the finger over the edge) and five along the top face's centre line.
"""

from __future__ import annotations

import numpy as np

import trimesh

from tac_maniskill.assets.shapes import BoxShape, LinkGeometry, MeshShape, ObjectGeometry
from tac_maniskill.assets.specs import BlockSpec

BLOCK_COLOR = (0.15, 0.45, 0.85, 1.0)
KEYPOINTS_PER_ROW = 5
NEAR_EDGE_DROP = 0.015  #: m, how far below the top edge the near-edge row sits on the near face


def block_keypoint_names() -> list[str]:
    return [f"near_edge_{i}" for i in range(KEYPOINTS_PER_ROW)] + [f"top_center_{i}" for i in range(KEYPOINTS_PER_ROW)]


def chamfered_box(size, chamfer: float) -> trimesh.Trimesh:
    """A box of full extents ``size`` (m), centred, whose twelve edges are cut ``chamfer`` (m)
    into both faces that meet there: the convex hull of each corner pulled in along two axes."""
    half = np.asarray(size, dtype=np.float64) / 2
    points = []
    for keep in range(3):  # the axis along which the corner point stays on the face
        inset = half - chamfer
        inset[keep] = half[keep]
        for signs in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
            points.append(signs * inset)
    return trimesh.convex.convex_hull(np.array(points))


def block_geometry(spec: BlockSpec) -> ObjectGeometry:
    sx, sy, sz = spec.size
    ys = np.linspace(-0.4, 0.4, KEYPOINTS_PER_ROW) * sy
    keypoints = {}
    for i, y in enumerate(ys):
        keypoints[f"near_edge_{i}"] = ("block", np.array([-sx / 2, y, sz / 2 - NEAR_EDGE_DROP]))
    for i, y in enumerate(ys):
        keypoints[f"top_center_{i}"] = ("block", np.array([0.0, y, sz / 2]))
    if spec.chamfer == 0.0:
        shape = BoxShape(half_size=(sx / 2, sy / 2, sz / 2))
    else:
        shape = MeshShape(chamfered_box(spec.size, spec.chamfer), key="chamfered_block")
    link = LinkGeometry([shape], BLOCK_COLOR)
    return ObjectGeometry({"block": link}, keypoints, axes_link="block")
