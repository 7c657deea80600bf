"""Door with a latched lever handle (see ``DoorSpec`` for frames and dimensions).

Links:
- ``frame``: fixed posts either side of the panel and a lintel (the articulation root; its
  frame is the door frame: on the hinge line at table height, x away from the robot, z up);
- ``door``: the panel on the hinge (frame on the hinge line, equal to the door frame when shut);
- ``handle``: the lever on its spindle (frame at the pivot on the lever axis).

Handle families (lever along +y from the pivot; c = ``handle_thickness``, L = ``handle_length``):
- ``cuboid``: square bar c x c;  ``cylinder``: round bar of diameter c;
- ``cranked``: square bar whose last part bends down into an L;
- ``curved``: round bar bending down along an arc (a non-convex mesh, hulls from coacd);
- ``knob``: round bar ending in a ball;
- ``config_a`` / ``config_b``: flat paddles that look alike; config_a is graspable along its
  whole length, config_b only near its tip (its root part is taller than the gripper opens).

Semantic keypoints (all on the handle link): ``handle_root`` (where the spindle meets the
panel), ``handle_middle`` (middle of the graspable part), ``handle_end`` (lever tip) and
``handle_top`` (top surface near the tip, where pressing turns the handle best).
"""

from __future__ import annotations

import numpy as np
import trimesh

from tac_maniskill.assets.shapes import (
    X_TO_Y,
    BoxShape,
    CylinderShape,
    LinkGeometry,
    MeshShape,
    ObjectGeometry,
    SphereShape,
)
from tac_maniskill.assets.specs import DoorSpec

FRAME_COLOR = (0.45, 0.32, 0.22, 1.0)
PANEL_COLOR = (0.82, 0.74, 0.60, 1.0)
HANDLE_COLOR = (0.75, 0.75, 0.78, 1.0)
PANEL_BOTTOM = 0.02  #: gap between the table and the panel, m
HINGE_GAP = 0.005  #: gap between the hinge line and the panel edge, m
POST_WIDTH = 0.04  #: m
SPINDLE_RADIUS = 0.009  #: m
PADDLE_THICKNESS = 0.012  #: config_a / config_b paddle depth along the door normal, m
PADDLE_HEIGHT = 0.032  #: graspable paddle height, m
CONFIG_B_ROOT_HEIGHT = 0.09  #: config_b root part: taller than the Panda opens (0.08 m)
CONFIG_B_GRIP_FRACTION = 0.35  #: config_b graspable fraction of the lever, at the tip
CURVE_BEND = np.deg2rad(50.0)  #: total bend of the curved lever


def handle_pivot(spec: DoorSpec) -> np.ndarray:
    """Handle frame origin in the door frame (m)."""
    return np.array([-spec.panel_thickness / 2 - spec.handle_standoff, -spec.panel_width - HINGE_GAP + spec.handle_edge_offset, spec.handle_height])


def tube_mesh(path: np.ndarray, radius: float, sections: int = 20) -> trimesh.Trimesh:
    """A closed (watertight) tube of circular cross-section along a polyline ``path`` (N, 3)."""
    path = np.asarray(path, dtype=np.float64)
    tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    ref = np.array([1.0, 0.0, 0.0])
    angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = []
    for p, t in zip(path, tangents):
        n1 = ref - t * (ref @ t)
        n1 /= np.linalg.norm(n1)
        n2 = np.cross(t, n1)
        rings.append(p + radius * (np.cos(angles)[:, None] * n1 + np.sin(angles)[:, None] * n2))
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


def curved_centerline(length: float, n: int = 24) -> np.ndarray:
    """Arc from the pivot along +y bending down (-z) by ``CURVE_BEND`` over ``length``."""
    radius = length / CURVE_BEND
    s = np.linspace(0, CURVE_BEND, n)
    return np.stack([np.zeros(n), radius * np.sin(s), -radius * (1 - np.cos(s))], axis=1)


def _lever(spec: DoorSpec) -> tuple[list, dict[str, np.ndarray]]:
    """Lever shapes and keypoints (handle frame) for the spec's family."""
    L, c = spec.handle_length, spec.handle_thickness
    fam = spec.handle_family
    bar_box = BoxShape(half_size=(c / 2, L / 2, c / 2), pos=(0, L / 2, 0))
    bar_cyl = CylinderShape(radius=c / 2, half_length=L / 2, pos=(0, L / 2, 0), quat=X_TO_Y)
    kp = {
        "handle_middle": np.array([0.0, L / 2, 0.0]),
        "handle_end": np.array([0.0, L, 0.0]),
        "handle_top": np.array([0.0, 0.8 * L, c / 2]),
    }
    if fam == "cuboid":
        return [bar_box], kp
    if fam == "cylinder":
        return [bar_cyl], kp
    if fam == "knob":
        r = 0.9 * c
        return [bar_cyl, SphereShape(radius=r, pos=(0, L, 0))], {**kp, "handle_end": np.array([0.0, L + r, 0.0])}
    if fam == "cranked":
        drop = 0.35 * L
        crank = BoxShape(half_size=(c / 2, c / 2, drop / 2), pos=(0, L - c / 2, -drop / 2))
        return [bar_box, crank], {**kp, "handle_middle": np.array([0.0, 0.45 * L, 0.0])}
    if fam == "curved":
        line = curved_centerline(L)
        mesh = tube_mesh(line, c / 2)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        at = lambda f: np.array([np.interp(f * arc[-1], arc, line[:, k]) for k in range(3)])  # noqa: E731
        bend = 0.8 * CURVE_BEND  # the tube's cross-section is tilted by the bend there
        top = at(0.8) + (c / 2) * np.array([0.0, np.sin(bend), np.cos(bend)])
        return [MeshShape(mesh, key="curved_lever")], {"handle_middle": at(0.5), "handle_end": line[-1].copy(), "handle_top": top}
    if fam in ("config_a", "config_b"):
        t, h = PADDLE_THICKNESS, PADDLE_HEIGHT
        tip = CylinderShape(radius=h / 2, half_length=t / 2, pos=(0, L, 0))
        kp_paddle = {**kp, "handle_top": np.array([0.0, 0.8 * L, h / 2]), "handle_end": np.array([0.0, L + h / 2, 0.0])}
        if fam == "config_a":
            return [BoxShape(half_size=(t / 2, L / 2, h / 2), pos=(0, L / 2, 0)), tip], kp_paddle
        grip = CONFIG_B_GRIP_FRACTION * L
        root = L - grip
        shapes = [
            BoxShape(half_size=(t / 2, root / 2, CONFIG_B_ROOT_HEIGHT / 2), pos=(0, root / 2, 0)),
            BoxShape(half_size=(t / 2, grip / 2, h / 2), pos=(0, root + grip / 2, 0)),
            tip,
        ]
        return shapes, {**kp_paddle, "handle_middle": np.array([0.0, root + grip / 2, 0.0])}
    raise ValueError(f"unknown handle family {fam!r}")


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
            # rosette around the spindle on the robot-side face
            CylinderShape(radius=0.025, half_length=0.004, pos=(-t / 2 - 0.004, pivot[1], pivot[2])),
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
