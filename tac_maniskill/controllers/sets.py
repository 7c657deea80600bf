"""The controller sets of the paper (Table II): TAC (Manual), TAC (Keypoints), TAC (Keypoints+Axes).

Keypoint indices follow the env's ``keypoint_names`` (:data:`KEYPOINT_NAMES`):

* button press: kp0 ``button_center``, kp1 ``button_rim``;
* block tumble: kp0–kp4 ``near_edge_0..4`` (a row on the face toward the robot, 1.5 cm under
  its top edge), kp5–kp9 ``top_center_0..4`` (a parallel row through the top's centre);
* door open: kp0 ``handle_root`` (where the handle meets the door), kp1 ``handle_middle``,
  kp2 ``handle_end``, kp3 ``handle_top``.

Object axes: button and block: the box/block frame (z up at rest; the block's x points away
from the robot, its y is the tumble axis); door: the handle link frame (x the door normal,
pointing away from the robot; y along the lever at rest, toward the hinge; z up at rest).

**TAC (Keypoints+Axes)** is generated from the keypoints × candidate axes following appendix B
(:func:`keypoints_axes_set`). The candidate axes are the world and object axes; appendix B's
rules, and therefore its counts, use only the object axes ("along each object axis", "the
handle axes"), so the world axes appear only in the hand-made sets. Interpretations, chosen so
that the counts come out as in Table II:

* button (14, 2 keypoints): per keypoint an error-axis attractor (2) and an attractor along
  each object axis (2 × 3 = 6, appendix B's "total of 6"), plus force controllers along ± each
  object axis without a position (6);
* block tumble (40, 10 keypoints): per keypoint an error-axis attractor (10) and a force
  attractor along each object axis (10 × 3 = 30). A force attractor pushes toward its
  keypoint along the axis (see ``specs``), so it needs no sign;
* door (51, 4 keypoints): gripper open and close (2); per keypoint an error-axis attractor
  (4); rotation controllers aligning each EE axis with ± each handle axis (3 × 3 × 2 = 18);
  per keypoint a curl attractor about each handle axis (4 × 3 = 12); force controllers along
  the negative handle axes without a position (3: −x pulls toward the robot); per keypoint a
  force attractor along each handle axis (4 × 3 = 12). The curl attractors turn right-handed
  about the *negative* handle axes, like the paper's force controllers: about −x_obj (the
  spindle's positive direction) that turns the lever tip down, which is what frees the latch.
  With a single keypoint (the paper's policy for learning keypoints, section VII-B: "the door
  opening can be performed with only 1 keypoint target") a curl about that keypoint would
  circle the grasp point itself, so the 3 curls turn about the handle axes through the handle
  frame's origin (its spindle, from the object state like the axes): ``curl(-x_obj)`` etc.,
  30 controllers in all.

**TAC (Manual)** uses hand-chosen controllers with the env's ground-truth semantic points as
targets (``ground_truth_targets``): button 5, tumble 11, door 9 (the paper's Table II: 10 and 8;
see :func:`manual_set`). **TAC (Keypoints)** is the
same list with the targets taken from the keypoint provider (the paper reuses the manual axes
with inferred keypoints), so with the ground-truth provider the two coincide.
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

from tac_maniskill.controllers.action import GRIPPER_CLOSED, GRIPPER_OPEN
from tac_maniskill.controllers.specs import (
    EE_AXES,
    OBJECT_AXES,
    Axis,
    ControllerSet,
    ControllerSpec,
    Gains,
    Kind,
)
from tac_maniskill.tasks import REGISTRY, TASK_KEYS

__all__ = [
    "TASKS",
    "SET_KINDS",
    "KEYPOINT_NAMES",
    "TASK_GAINS",
    "TASK_REFRESH",
    "manual_set",
    "keypoints_set",
    "keypoints_axes_set",
    "controller_set",
    "named_controllers",
    "resolve_controllers",
]

TASKS = TASK_KEYS
SET_KINDS = ("manual", "keypoints", "keypoints+axes")

# Per-task views of the task registry (:mod:`tac_maniskill.tasks`, where the values are set and
# explained), by task key.
KEYPOINT_NAMES = {t.task: t.keypoint_names for t in REGISTRY.values()}
TASK_GAINS = {t.task: Gains(**t.gains) for t in REGISTRY.values()}
TASK_REFRESH = {t.task: t.refresh for t in REGISTRY.values()}
_DEFAULT_GRIPPER = {t.task: {"open": GRIPPER_OPEN, "closed": GRIPPER_CLOSED}[t.default_gripper] for t in REGISTRY.values()}

W = {c: Axis("w", i) for i, c in enumerate("xyz")}
O = {c: Axis("obj", i) for i, c in enumerate("xyz")}
E = {c: Axis("ee", i) for i, c in enumerate("xyz")}


def _check_task(task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed {list(TASKS)}")


def _pos(kp: int, axis: Optional[Axis], g: Gains) -> ControllerSpec:
    return ControllerSpec(Kind.POSITION, keypoint=kp, axis=axis, gains=g)


def _force(axis: Axis, g: Gains, kp: Optional[int] = None) -> ControllerSpec:
    return ControllerSpec(Kind.FORCE, keypoint=kp, axis=axis, gains=g)


def _curl(kp: Optional[int], axis: Axis, g: Gains) -> ControllerSpec:
    return ControllerSpec(Kind.CURL, keypoint=kp, axis=axis, gains=g)


def _rot(ee: Axis, target: Axis, g: Gains) -> ControllerSpec:
    return ControllerSpec(Kind.ROTATION, axis=target, ee_axis=ee, gains=g)


def _gripper(value: float) -> ControllerSpec:
    return ControllerSpec(Kind.GRIPPER, gripper=value)


def _manual_controllers(task: str, g: Gains) -> list[ControllerSpec]:
    if task == "button_press":
        return [
            _pos(0, None, g),  # reach the button centre
            _pos(0, O["x"], g),  # line up over it in the box-top plane
            _pos(0, O["y"], g),
            _force(-O["z"], g),  # press
            _force(O["z"], g),  # back off
        ]
    if task == "block_tumble":
        return [
            _pos(0, None, g),  # reach the near top edge: left, middle, right
            _pos(2, None, g),
            _pos(4, None, g),
            _force(O["x"], g, kp=5),  # push across the top toward the top centre row
            _force(O["x"], g, kp=7),
            _force(O["x"], g, kp=9),
            _pos(2, O["y"], g),  # line up with the edge's middle sideways
            _pos(2, W["z"], g),  # and in height
            _force(O["z"], g, kp=2),  # settle at the edge's height
            _force(O["x"], g, kp=2),  # come back to the edge's plane
            _force(O["z"], g, kp=7),  # rise toward the top while pushing: a deep block tips only then
        ]
    return [
        _gripper(GRIPPER_OPEN),
        _gripper(GRIPPER_CLOSED),
        _pos(3, None, g),  # reach the lever near its tip (handle_top)
        _force(O["z"], g, kp=3),  # rise to the lever's height
        _force(O["y"], g, kp=3),  # and line up with it sideways before reaching in
        _rot(E["z"], -O["y"], g),  # point along the lever toward the spindle ...
        _rot(E["y"], O["z"], g),  # ... with the fingers opening across it (they take it from the side)
        _curl(0, -O["x"], g),  # turn the lever tip down about the spindle
        _force(-O["x"], g),  # pull the door toward the robot
    ]


def manual_set(task: str) -> ControllerSet:
    """TAC (Manual): hand-chosen controllers, ground-truth targets (button 5, tumble 11, door 9).

    The block has one more than the paper's 10, the rise toward the top while pushing
    (``force(z_obj)@kp7``): the scripted block plan kept to the other 10 (a scratch variant of
    ``scripted_tac.py``) tipped 6 of the 15 held-out blocks (the deep ones slide), through
    these 11 it tips 15 of 15 (``scripted_tac.py --controller-set manual``).

    The door has one more than the paper's 8, the sideways line-up with the lever
    (``force(y_obj)@kp3``): the scripted door plan cut to 2 levels and kept to the other 8
    opened 9 of the 15 held-out doors (a scratch variant of ``scripted_tac.py``), through
    these 9 it opens 15 of 15 (``scripted_tac.py --controller-set manual --max-levels 2``)."""
    _check_task(task)
    return ControllerSet(
        "manual",
        task,
        tuple(_manual_controllers(task, TASK_GAINS[task])),
        len(KEYPOINT_NAMES[task]),
        ground_truth_targets=True,
        default_gripper=_DEFAULT_GRIPPER[task],
        refresh=TASK_REFRESH[task],
    )


def keypoints_set(task: str) -> ControllerSet:
    """TAC (Keypoints): the manual controllers and axes, targets from the keypoint provider."""
    _check_task(task)
    return ControllerSet(
        "keypoints",
        task,
        tuple(_manual_controllers(task, TASK_GAINS[task])),
        len(KEYPOINT_NAMES[task]),
        default_gripper=_DEFAULT_GRIPPER[task],
        refresh=TASK_REFRESH[task],
    )


def keypoints_axes_set(
    task: str,
    num_keypoints: Optional[int] = None,
    object_axes: Sequence[Axis] = OBJECT_AXES,
) -> ControllerSet:
    """TAC (Keypoints+Axes): generated from keypoints × candidate object axes (appendix B).

    Args:
        task: task key.
        num_keypoints: keypoints the provider returns (default the paper's 2 / 10 / 4); the
            generated set grows with it by the same rules.
        object_axes: the candidate object axes (default x, y, z of the object frame).

    Returns:
        14 (button), 40 (tumble) or 51 (door) controllers with the default arguments.
    """
    _check_task(task)
    k = len(KEYPOINT_NAMES[task]) if num_keypoints is None else int(num_keypoints)
    if k < 1:
        raise ValueError(f"num_keypoints={num_keypoints!r}: need at least one keypoint")
    g = TASK_GAINS[task]
    kps = range(k)
    out: list[ControllerSpec] = []
    if task == "button_press":
        out += [_pos(i, None, g) for i in kps]
        out += [_pos(i, a, g) for i in kps for a in object_axes]
        out += [_force(sa, g) for a in object_axes for sa in (a, -a)]
    elif task == "block_tumble":
        out += [_pos(i, None, g) for i in kps]
        out += [_force(a, g, kp=i) for i in kps for a in object_axes]
    else:
        out += [_gripper(GRIPPER_OPEN), _gripper(GRIPPER_CLOSED)]
        out += [_pos(i, None, g) for i in kps]
        out += [_rot(e, sa, g) for e in EE_AXES for a in object_axes for sa in (a, -a)]
        # one keypoint: a curl about it would circle the grasp point itself (radius 0 while
        # holding the lever), so the curls turn about the handle's own axes through its frame
        # origin (the spindle), read from the object state like the axes
        curl_centres = kps if k > 1 else [None]
        out += [_curl(i, -a, g) for i in curl_centres for a in object_axes]
        out += [_force(-a, g) for a in object_axes]
        out += [_force(a, g, kp=i) for i in kps for a in object_axes]
    return ControllerSet(
        "keypoints+axes", task, tuple(out), k, default_gripper=_DEFAULT_GRIPPER[task], refresh=TASK_REFRESH[task]
    )


def controller_set(kind: str, task: str, num_keypoints: Optional[int] = None) -> ControllerSet:
    """The set called ``kind`` ("manual", "keypoints" or "keypoints+axes") for ``task``."""
    if kind == "manual":
        return manual_set(task)
    if kind == "keypoints":
        return keypoints_set(task)
    if kind == "keypoints+axes":
        return keypoints_axes_set(task, num_keypoints)
    raise ValueError(f"unknown controller set {kind!r}; allowed {list(SET_KINDS)} or a list of controller names/specs")


def named_controllers(task: str, num_keypoints: Optional[int] = None) -> dict[str, ControllerSpec]:
    """Every controller of the task's sets by name (Keypoints+Axes first, then the manual
    ones): the names a custom list may use."""
    out: dict[str, ControllerSpec] = {}
    for s in (keypoints_axes_set(task, num_keypoints), keypoints_set(task)):
        for c in s:
            out.setdefault(c.name, c)
    return out


ControllersArg = Union[str, ControllerSet, Sequence[Union[str, ControllerSpec]]]


def resolve_controllers(controllers: ControllersArg, task: str, num_keypoints: int) -> ControllerSet:
    """The set ``TACWrapper(controllers=...)`` names for ``task`` with ``num_keypoints`` keypoints:
    a set kind ("manual", "keypoints", "keypoints+axes"), a :class:`ControllerSet` (for this
    task), or a list of controller names (from the task's sets, :func:`named_controllers`)
    and/or :class:`ControllerSpec`; a list makes a "custom" set with the task's default gripper
    and keypoint refresh. Anything else is a ValueError listing what is allowed."""
    if isinstance(controllers, ControllerSet):
        if controllers.task != task:
            raise ValueError(f"the controller set is for {controllers.task!r}, the env is {task!r}")
        return controllers
    if isinstance(controllers, str):
        if controllers not in SET_KINDS:
            raise ValueError(f"unknown controller set {controllers!r}; allowed {list(SET_KINDS)}, a ControllerSet or a list of names")
        return controller_set(controllers, task, num_keypoints if controllers == "keypoints+axes" else None)
    if not isinstance(controllers, (list, tuple)):
        raise ValueError(
            f"controllers={controllers!r}: allowed {', '.join(map(repr, SET_KINDS))}, a ControllerSet or a list of "
            "controller names (from the task's sets) and/or ControllerSpecs"
        )
    items = list(controllers)
    if not items:
        raise ValueError("controllers: an empty list; give at least one controller")
    valid = named_controllers(task, num_keypoints)
    specs = []
    for item in items:
        if isinstance(item, ControllerSpec):
            specs.append(item)
        elif isinstance(item, str) and item in valid:
            specs.append(valid[item])
        else:
            raise ValueError(f"unknown controller {item!r} for {task}; valid names: {list(valid)}")
    default = controller_set("keypoints+axes", task, num_keypoints)
    return ControllerSet("custom", task, tuple(specs), num_keypoints, default_gripper=default.default_gripper, refresh=default.refresh)
