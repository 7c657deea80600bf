"""Button on a box: a fixed box link and a button cap on a prismatic joint (see ``ButtonSpec``).

Links: ``box`` (frame at the centre of the box footprint on the table) and ``button`` (frame at
the button's centre on the box top, at rest). The cap reaches below the box top by the travel
so that a pressed button never leaves a gap.
"""

from __future__ import annotations

import numpy as np

from tac_maniskill.assets.shapes import X_TO_Z, BoxShape, CylinderShape, LinkGeometry, ObjectGeometry
from tac_maniskill.assets.specs import ButtonSpec

BOX_COLOR = (0.55, 0.57, 0.62, 1.0)
BUTTON_COLOR = (0.85, 0.12, 0.10, 1.0)


def button_joint_origin(spec: ButtonSpec) -> np.ndarray:
    """Button frame origin in the box frame (m)."""
    return np.array([spec.button_offset[0], spec.button_offset[1], spec.box_size[2]])


def button_geometry(spec: ButtonSpec) -> ObjectGeometry:
    bx, by, bz = spec.box_size
    box = LinkGeometry([BoxShape(half_size=(bx / 2, by / 2, bz / 2), pos=(0, 0, bz / 2))], BOX_COLOR)
    bottom = -spec.travel - 0.002
    half = (spec.button_height - bottom) / 2
    centre = (0.0, 0.0, bottom + half)
    r = spec.button_radius
    if spec.button_shape == "cylinder":
        cap = CylinderShape(radius=r, half_length=half, pos=centre, quat=X_TO_Z)
    else:
        cap = BoxShape(half_size=(r, r, half), pos=centre)
    top = spec.button_height
    keypoints = {
        "button_center": ("button", np.array([0.0, 0.0, top])),
        "button_rim": ("button", np.array([-r, 0.0, top])),
    }
    return ObjectGeometry({"box": box, "button": LinkGeometry([cap], BUTTON_COLOR)}, keypoints, axes_link="box")
