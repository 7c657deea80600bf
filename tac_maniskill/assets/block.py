"""Block for tumbling: one cuboid link (see ``BlockSpec``), frame at its centre.

Ten semantic keypoints, spread over 80% of the block's width: five near the top edge that faces
the robot (on the near, -x, face, ``NEAR_EDGE_DROP`` below the top edge, where a push tips the
block rather than sliding the finger over the edge) and five along the top face's centre line.
"""

from __future__ import annotations

import numpy as np

from tac_maniskill.assets.shapes import BoxShape, LinkGeometry, ObjectGeometry
from tac_maniskill.assets.specs import BlockSpec

BLOCK_COLOR = (0.15, 0.45, 0.85, 1.0)
KEYPOINTS_PER_ROW = 5
NEAR_EDGE_DROP = 0.015  #: m, how far below the top edge the near-edge row sits on the near face


def block_keypoint_names() -> list[str]:
    return [f"near_edge_{i}" for i in range(KEYPOINTS_PER_ROW)] + [f"top_center_{i}" for i in range(KEYPOINTS_PER_ROW)]


def block_geometry(spec: BlockSpec) -> ObjectGeometry:
    sx, sy, sz = spec.size
    ys = np.linspace(-0.4, 0.4, KEYPOINTS_PER_ROW) * sy
    keypoints = {}
    for i, y in enumerate(ys):
        keypoints[f"near_edge_{i}"] = ("block", np.array([-sx / 2, y, sz / 2 - NEAR_EDGE_DROP]))
    for i, y in enumerate(ys):
        keypoints[f"top_center_{i}"] = ("block", np.array([0.0, y, sz / 2]))
    link = LinkGeometry([BoxShape(half_size=(sx / 2, sy / 2, sz / 2))], BLOCK_COLOR)
    return ObjectGeometry({"block": link}, keypoints, axes_link="block")
