"""Door with a latched lever handle (see ``DoorSpec`` for frames and dimensions).

Links:
- ``frame``: fixed posts either side of the panel and a lintel (the articulation root; its
  frame is the door frame: on the hinge line at table height, x away from the robot, z up);
- ``door``: the panel on the hinge (frame on the hinge line, equal to the door frame when shut);
- ``handle``: the lever on its spindle (frame at the pivot on the lever axis).

Handle families (lever along +y from the pivot; c = ``handle_thickness``, L = ``handle_length``):
- ``cuboid``: square bar c x c;  ``cylinder``: round bar of diameter c;
- ``cranked``: square bar that steps down by ``crank_drop`` x L at ``crank_position`` x L: an L
  at the tip (the default), or a Z whose part past the crank is the grip;
- ``curved``: round bar bending down along an arc of ``curve_bend`` (a non-convex mesh, hulls
  from coacd);
- ``knob``: round bar ending in a ball of radius ``knob_radius_ratio`` x c;
- ``config_a`` / ``config_b``: flat paddles (``paddle_thickness`` x ``paddle_height``) that look
  alike; config_a is graspable along its whole length, config_b only near its tip (its root
  part is taller than the gripper opens).

``handle_section`` replaces a bar family's section: round (diameter c), rectangular or rounded
rectangle (c deep along x, ``section_aspect`` x c tall). Round and rectangular straight pieces
are primitives; rounded ones are convex meshes (one hull each, no coacd), bent ones non-convex
meshes (coacd). ``handle_backing`` puts a rosette, a back plate or nothing on the panel.

Semantic keypoints (all on the handle link): ``handle_root`` (where the spindle meets the
panel), ``handle_middle`` (middle of the graspable part), ``handle_end`` (lever tip) and
``handle_top`` (top surface near the tip, where pressing turns the handle best).
"""

from __future__ import annotations

import numpy as np
import trimesh

from tac_maniskill.assets.shapes import (
    X_TO_Y,
    X_TO_Z,
    BoxShape,
    CylinderShape,
    LinkGeometry,
    MeshShape,
    ObjectGeometry,
    SphereShape,
)
from tac_maniskill.assets.specs import CURVE_BEND_DEFAULT, DoorSpec

FRAME_COLOR = (0.45, 0.32, 0.22, 1.0)
PANEL_COLOR = (0.82, 0.74, 0.60, 1.0)
HANDLE_COLOR = (0.75, 0.75, 0.78, 1.0)
PANEL_BOTTOM = 0.02  #: gap between the table and the panel, m
HINGE_GAP = 0.005  #: gap between the hinge line and the panel edge, m
POST_WIDTH = 0.04  #: m
SPINDLE_RADIUS = 0.009  #: m
CONFIG_B_ROOT_HEIGHT = 0.09  #: config_b root part: taller than the Panda opens (0.08 m)
CONFIG_B_GRIP_FRACTION = 0.35  #: config_b graspable fraction of the lever, at the tip
ROSETTE_RADIUS = 0.025  #: m
BACKING_THICKNESS = 0.008  #: rosette and back plate, along the door normal, m
BACK_PLATE_HALF_SIZE = (0.022, 0.07)  #: back plate half width (y) and half height (z), m
BACK_PLATE_DROP = 0.03  #: back plate centre below the pivot, m
ROUNDED_CORNER_FRACTION = 0.5  #: rounded-rectangle corner radius / the shorter half side
CORNER_POINTS = 6  #: points per rounded corner of a section profile
KNOB_SMOOTH_SUBDIVISIONS = 4  #: icosphere subdivisions of a smooth knob visual (default 2)


def handle_pivot(spec: DoorSpec) -> np.ndarray:
    """Handle frame origin in the door frame (m)."""
    return np.array([-spec.panel_thickness / 2 - spec.handle_standoff, -spec.panel_width - HINGE_GAP + spec.handle_edge_offset, spec.handle_height])


def section_profile(depth: float, height: float, corner_fraction: float) -> np.ndarray:
    """A convex section outline (K, 2), counter-clockwise: (across x, across the bend plane), m.
    ``corner_fraction`` 0 gives a rectangle, else corners of radius ``corner_fraction`` x the
    shorter half side."""
    a, b = depth / 2, height / 2
    if corner_fraction == 0.0:
        return np.array([[a, b], [-a, b], [-a, -b], [a, -b]])
    r = corner_fraction * min(a, b)
    points = []
    for cx, cy, start in ((a - r, b - r, 0.0), (-a + r, b - r, 0.5 * np.pi), (-a + r, -b + r, np.pi), (a - r, -b + r, 1.5 * np.pi)):
        s = np.linspace(start, start + 0.5 * np.pi, CORNER_POINTS)
        points.append(np.stack([cx + r * np.cos(s), cy + r * np.sin(s)], axis=1))
    return np.concatenate(points)


def tube_mesh(path: np.ndarray, radius: float | None = None, sections: int = 20, profile: np.ndarray | None = None) -> trimesh.Trimesh:
    """A closed (watertight) tube along a polyline ``path`` (N, 3): of circular cross-section
    (``radius``, ``sections`` points a ring), or of a convex ``profile`` (K, 2) whose first
    coordinate runs along the x axis (made normal to the path) and second along path x that."""
    path = np.asarray(path, dtype=np.float64)
    tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    ref = np.array([1.0, 0.0, 0.0])
    if profile is None:
        angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    else:
        profile = np.asarray(profile, dtype=np.float64)
        sections = len(profile)
    rings = []
    for p, t in zip(path, tangents):
        n1 = ref - t * (ref @ t)
        n1 /= np.linalg.norm(n1)
        n2 = np.cross(t, n1)
        if profile is None:
            rings.append(p + radius * (np.cos(angles)[:, None] * n1 + np.sin(angles)[:, None] * n2))
        else:
            rings.append(p + profile[:, :1] * n1 + profile[:, 1:] * n2)
    verts = np.concatenate(rings + [path[:1], path[-1:]])
    n, m = len(path), sections
    faces = []
    for i in range(n - 1):
        for j in range(m):
            a, b = i * m + j, i * m + (j + 1) % m
            c, d = a + m, b + m
            faces += [[a, b, d], [a, d, c]]
    start, end = n * m, n * m + 1
    for j in range(m):
        faces.append([start, (j + 1) % m, j])
        faces.append([end, (n - 1) * m + j, (n - 1) * m + (j + 1) % m])
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    mesh.fix_normals()
    return mesh


def curved_centerline(length: float, bend: float = CURVE_BEND_DEFAULT, n: int = 24) -> np.ndarray:
    """Arc from the pivot along +y bending down (-z) by ``bend`` (rad) over ``length`` (m)."""
    radius = length / bend
    s = np.linspace(0, bend, n)
    return np.stack([np.zeros(n), radius * np.sin(s), -radius * (1 - np.cos(s))], axis=1)


def _profile(spec: DoorSpec) -> np.ndarray | None:
    """The section outline of a swept lever piece, or None for a round (circular tube) one."""
    section = spec.section()
    if section == "round":
        return None
    corner = ROUNDED_CORNER_FRACTION if section == "rounded_rectangle" else 0.0
    return section_profile(spec.handle_thickness, spec.section_height(), corner)


def _bar_along_y(spec: DoorSpec, y0: float, y1: float, z: float = 0.0):
    """A straight lever piece from y0 to y1 (m) at height z with the spec's bar section."""
    c, h = spec.handle_thickness, spec.section_height()
    centre = (0, (y0 + y1) / 2, z)
    section = spec.section()
    if section == "round":
        return CylinderShape(radius=c / 2, half_length=(y1 - y0) / 2, pos=centre, quat=X_TO_Y)
    if section == "rectangular":
        return BoxShape(half_size=(c / 2, (y1 - y0) / 2, h / 2), pos=centre)
    path = np.array([[0.0, y0, z], [0.0, y1, z]])
    return MeshShape(tube_mesh(path, profile=_profile(spec)), key="rounded_bar")


def _bar_along_z(spec: DoorSpec, y: float, z0: float, z1: float):
    """A vertical lever piece (the crank) at y from z0 up to z1 (m); the section turns with the
    bar, so its height lies along y."""
    c, h = spec.handle_thickness, spec.section_height()
    section = spec.section()
    if section == "round":
        return CylinderShape(radius=c / 2, half_length=(z1 - z0) / 2, pos=(0, y, (z0 + z1) / 2), quat=X_TO_Z)
    if section == "rectangular":
        return BoxShape(half_size=(c / 2, h / 2, (z1 - z0) / 2), pos=(0, y, (z0 + z1) / 2))
    path = np.array([[0.0, y, z1], [0.0, y, z0]])
    return MeshShape(tube_mesh(path, profile=_profile(spec)), key="rounded_crank")


def _lever(spec: DoorSpec) -> tuple[list, dict[str, np.ndarray]]:
    """Lever shapes and keypoints (handle frame) for the spec's family."""
    L, c = spec.handle_length, spec.handle_thickness
    h = spec.section_height()  # c unless a rectangular section says otherwise
    fam = spec.handle_family
    kp = {
        "handle_middle": np.array([0.0, L / 2, 0.0]),
        "handle_end": np.array([0.0, L, 0.0]),
        "handle_top": np.array([0.0, 0.8 * L, h / 2]),
    }
    if fam in ("cuboid", "cylinder"):
        return [_bar_along_y(spec, 0.0, L)], kp
    if fam == "knob":
        r = spec.knob_radius_ratio * c
        subdivisions = KNOB_SMOOTH_SUBDIVISIONS if spec.knob_smooth_visual else 2
        ball = SphereShape(radius=r, pos=(0, L, 0), visual_subdivisions=subdivisions)
        return [_bar_along_y(spec, 0.0, L), ball], {**kp, "handle_end": np.array([0.0, L + r, 0.0])}
    if fam == "cranked":
        drop = spec.crank_drop * L
        if spec.crank_position == 1.0:  # an L: the bar, then a drop at its tip
            crank = _bar_along_z(spec, L - h / 2, -drop, 0.0)
            return [_bar_along_y(spec, 0.0, L), crank], {**kp, "handle_middle": np.array([0.0, 0.45 * L, 0.0])}
        # a Z: the bar to the crank, the drop, and the grip from the crank to the tip below
        at = spec.crank_position * L
        shapes = [_bar_along_y(spec, 0.0, at), _bar_along_z(spec, at - h / 2, -drop, 0.0), _bar_along_y(spec, at - h, L, -drop)]
        return shapes, {
            "handle_middle": np.array([0.0, (at + L) / 2, -drop]),
            "handle_end": np.array([0.0, L, -drop]),
            "handle_top": np.array([0.0, at + 0.6 * (L - at), -drop + h / 2]),
        }
    if fam == "curved":
        bend = spec.curve_bend
        line = curved_centerline(L, bend)
        profile = _profile(spec)
        mesh = tube_mesh(line, c / 2) if profile is None else tube_mesh(line, profile=profile)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        at = lambda f: np.array([np.interp(f * arc[-1], arc, line[:, k]) for k in range(3)])  # noqa: E731
        tilt = 0.8 * bend  # the tube's cross-section is tilted by the bend there
        top = at(0.8) + (h / 2) * np.array([0.0, np.sin(tilt), np.cos(tilt)])
        key = "curved_lever" if profile is None else f"curved_lever_{spec.section()}"
        return [MeshShape(mesh, key=key)], {"handle_middle": at(0.5), "handle_end": line[-1].copy(), "handle_top": top}
    if fam in ("config_a", "config_b"):
        t, ph = spec.paddle_thickness, spec.paddle_height
        tip = CylinderShape(radius=ph / 2, half_length=t / 2, pos=(0, L, 0))
        kp_paddle = {**kp, "handle_top": np.array([0.0, 0.8 * L, ph / 2]), "handle_end": np.array([0.0, L + ph / 2, 0.0])}
        if fam == "config_a":
            return [BoxShape(half_size=(t / 2, L / 2, ph / 2), pos=(0, L / 2, 0)), tip], kp_paddle
        grip = CONFIG_B_GRIP_FRACTION * L
        root = L - grip
        shapes = [
            BoxShape(half_size=(t / 2, root / 2, CONFIG_B_ROOT_HEIGHT / 2), pos=(0, root / 2, 0)),
            BoxShape(half_size=(t / 2, grip / 2, ph / 2), pos=(0, root + grip / 2, 0)),
            tip,
        ]
        return shapes, {**kp_paddle, "handle_middle": np.array([0.0, root + grip / 2, 0.0])}
    raise ValueError(f"unknown handle family {fam!r}")


def _backing(spec: DoorSpec, pivot: np.ndarray) -> list:
    """What sits on the panel's robot-side face around the spindle (door-link frame)."""
    x = -spec.panel_thickness / 2 - BACKING_THICKNESS / 2
    if spec.handle_backing == "rosette":
        return [CylinderShape(radius=ROSETTE_RADIUS, half_length=BACKING_THICKNESS / 2, pos=(x, pivot[1], pivot[2]))]
    if spec.handle_backing == "back_plate":
        half_w, half_h = BACK_PLATE_HALF_SIZE
        return [BoxShape(half_size=(BACKING_THICKNESS / 2, half_w, half_h), pos=(x, pivot[1], pivot[2] - BACK_PLATE_DROP))]
    return []


def door_geometry(spec: DoorSpec) -> ObjectGeometry:
    W, H, t = spec.panel_width, spec.panel_height, spec.panel_thickness
    top = PANEL_BOTTOM + H
    post_h = top + 0.03
    # the panel's hinge-side corner swings on a circle of this radius about the hinge line
    hinge_clear = float(np.hypot(t / 2, HINGE_GAP)) + 0.002
    frame = LinkGeometry(
        [
            # hinge-side post, free-edge post (the jamb) and lintel; all clear of the panel's sweep
            BoxShape(half_size=(t / 2, POST_WIDTH / 2, post_h / 2), pos=(0, hinge_clear + POST_WIDTH / 2, post_h / 2)),
            BoxShape(half_size=(t / 2, POST_WIDTH / 2, post_h / 2), pos=(0, -W - HINGE_GAP - 0.012 - POST_WIDTH / 2, post_h / 2)),
            BoxShape(half_size=(t / 2, W / 2 + POST_WIDTH + 0.01, 0.015), pos=(0, -W / 2, post_h + 0.015)),
        ],
        FRAME_COLOR,
    )
    pivot = handle_pivot(spec)
    panel = LinkGeometry(
        [
            BoxShape(half_size=(t / 2, W / 2, H / 2), pos=(0, -HINGE_GAP - W / 2, PANEL_BOTTOM + H / 2)),
            *_backing(spec, pivot),
        ],
        PANEL_COLOR,
    )
    s = spec.handle_standoff
    spindle = CylinderShape(radius=SPINDLE_RADIUS, half_length=s / 2, pos=(s / 2, 0, 0))
    lever, keypoints = _lever(spec)
    handle = LinkGeometry([spindle, *lever], HANDLE_COLOR)
    keypoints = {"handle_root": np.array([s, 0.0, 0.0]), **keypoints}
    return ObjectGeometry(
        {"frame": frame, "door": panel, "handle": handle},
        {name: ("handle", p) for name, p in keypoints.items()},
        axes_link="handle",
    )
