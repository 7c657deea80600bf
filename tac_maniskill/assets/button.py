"""Button on a box: a fixed box link and a button cap on a prismatic joint (see ``ButtonSpec``).

Links: ``box`` (frame at the centre of the box footprint on the table) and ``button`` (frame at
the button's centre on the box top, at rest). The cap reaches below the box top by the travel
so that a pressed button never leaves a gap. A ``domed`` cap rises ``DOME_FRACTION`` of its
height above the box top toward its centre (a paraboloid over the footprint; a convex mesh,
one hull, no coacd); its centre keeps the height ``button_height``.
"""

from __future__ import annotations

import numpy as np

import trimesh

from tac_maniskill.assets.shapes import X_TO_Z, BoxShape, CylinderShape, LinkGeometry, MeshShape, ObjectGeometry
from tac_maniskill.assets.specs import ButtonSpec

BOX_COLOR = (0.55, 0.57, 0.62, 1.0)
BUTTON_COLOR = (0.85, 0.12, 0.10, 1.0)
DOME_FRACTION = 0.35  #: a domed cap's rise (centre above rim) / button_height
DOME_RINGS = 8  #: rings of points on a dome from rim to centre
DOME_SECTIONS = 32  #: points around each ring


def dome_rise(spec: ButtonSpec) -> float:
    """How far a domed cap's centre stands above its rim (m); 0 for a flat cap."""
    return DOME_FRACTION * spec.button_height if spec.cap_shape == "domed" else 0.0


def cap_top_height(spec: ButtonSpec, x: float, y: float) -> float:
    """Height of the cap's top (m, button frame) at (x, y) on its footprint: the dome is
    z = button_height - rise * rho^2, rho = distance / radius (a cuboid's corners drop by 2 rise)."""
    return spec.button_height - dome_rise(spec) * (x * x + y * y) / spec.button_radius**2


def _domed_cap(spec: ButtonSpec, bottom: float) -> trimesh.Trimesh:
    r = spec.button_radius
    angles = np.linspace(0, 2 * np.pi, DOME_SECTIONS, endpoint=False)
    if spec.button_shape == "cylinder":
        rim = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    else:  # the square's outline, sampled at the same angles
        rim = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        rim /= np.abs(rim).max(axis=1, keepdims=True)
    points = [np.column_stack([r * rim, np.full(len(rim), bottom)])]
    for f in np.linspace(1.0, 0.0, DOME_RINGS, endpoint=False):
        xy = f * r * rim
        points.append(np.column_stack([xy, [cap_top_height(spec, x, y) for x, y in xy]]))
    points.append([[0.0, 0.0, spec.button_height]])
    return trimesh.convex.convex_hull(np.concatenate(points))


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
    if spec.cap_shape == "domed":
        cap = MeshShape(_domed_cap(spec, bottom), key=f"button_cap_domed_{spec.button_shape}")
    elif spec.button_shape == "cylinder":
        cap = CylinderShape(radius=r, half_length=half, pos=centre, quat=X_TO_Z)
    else:
        cap = BoxShape(half_size=(r, r, half), pos=centre)
    keypoints = {
        "button_center": ("button", np.array([0.0, 0.0, spec.button_height])),
        "button_rim": ("button", np.array([-r, 0.0, cap_top_height(spec, -r, 0.0)])),
    }
    return ObjectGeometry({"box": box, "button": LinkGeometry([cap], BUTTON_COLOR)}, keypoints, axes_link="box")
