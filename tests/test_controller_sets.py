"""Controller sets (paper Table II) and the batched evaluation of controllers as data."""

import math
import re

import numpy as np
import pytest
import torch

from tac_maniskill.controllers import (
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    SET_KINDS,
    TASKS,
    Axis,
    ControllerPlan,
    ControllerSet,
    ControllerSpec,
    EEState,
    Kind,
    Targets,
    axis_angle_to_matrix,
    candidate_axes,
    controller_set,
    keypoints_axes_set,
    keypoints_set,
    manual_set,
    named_controllers,
)
from tac_maniskill.controllers.sets import KEYPOINT_NAMES

# the paper's Table II, except the manual block and door sets: 11 and 9, not 10 and 8 (see manual_set)
SIZES = {"button_press": (5, 14, 2), "block_tumble": (11, 40, 10), "door_open": (9, 51, 4)}

NAME = re.compile(
    r"^(pos\((err|-?[xyz]_(w|obj))\)@kp\d+"
    r"|force\(-?[xyz]_(w|obj)\)(@kp\d+)?"
    r"|curl\(-?[xyz]_(w|obj)\)(@kp\d+)?"
    r"|rot\(-?[xyz]_ee->-?[xyz]_(w|obj)\)"
    r"|gripper\((open|close)\))$"
)


@pytest.mark.parametrize("task", TASKS)
def test_set_sizes_match_table_ii(task):
    manual, kpa, k = SIZES[task]
    assert len(manual_set(task)) == manual
    assert len(keypoints_set(task)) == manual
    assert len(keypoints_axes_set(task)) == kpa
    assert keypoints_axes_set(task).num_keypoints == k == len(KEYPOINT_NAMES[task])
    used = {c.keypoint for c in keypoints_axes_set(task) if c.keypoint is not None}
    assert used == set(range(k))  # every keypoint parameterises some controller


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("kind", SET_KINDS)
def test_names_unique_and_readable(task, kind):
    names = controller_set(kind, task).names
    assert len(set(names)) == len(names)
    for n in names:
        assert NAME.match(n), n


def test_keypoints_set_reuses_the_manual_controllers_with_provider_targets():
    for task in TASKS:
        assert manual_set(task).controllers == keypoints_set(task).controllers
        assert manual_set(task).ground_truth_targets and not keypoints_set(task).ground_truth_targets


def test_door_set_composition_follows_appendix_b():
    s = keypoints_axes_set("door_open")
    kinds = [c.variant for c in s]
    assert kinds.count("gripper") == 2
    assert kinds.count("pos_err") == 4
    assert kinds.count("rot") == 18
    assert kinds.count("curl") == 12
    assert kinds.count("force") == 3 and all(c.axis.sign < 0 for c in s if c.variant == "force")
    assert kinds.count("force_kp") == 12
    assert "force(-x_obj)" in s.names and "curl(-x_obj)@kp0" in s.names and "rot(z_ee->-y_obj)" in s.names


def test_button_and_block_sets_follow_appendix_b():
    b = keypoints_axes_set("button_press")
    assert [c.variant for c in b].count("pos_err") == 2
    assert [c.variant for c in b].count("pos_axis") == 6
    assert sorted(n for n in b.names if n.startswith("force")) == sorted(
        f"force({s}{a}_obj)" for a in "xyz" for s in ("", "-")
    )
    t = keypoints_axes_set("block_tumble")
    assert [c.variant for c in t].count("pos_err") == 10
    assert [c.variant for c in t].count("force_kp") == 30


def test_generated_set_grows_with_the_keypoints():
    assert len(keypoints_axes_set("button_press", num_keypoints=3)) == 3 + 9 + 6
    assert len(keypoints_axes_set("door_open", num_keypoints=5)) == 2 + 5 + 18 + 15 + 3 + 15
    assert len(keypoints_axes_set("door_open", num_keypoints=1)) == 2 + 1 + 18 + 3 + 3 + 3


def test_single_keypoint_door_set_curls_about_the_object_origin():
    single = keypoints_axes_set("door_open", num_keypoints=1)
    curls = [c for c in single if c.kind is Kind.CURL]
    assert [c.name for c in curls] == ["curl(-x_obj)", "curl(-y_obj)", "curl(-z_obj)"]
    assert all(c.keypoint is None and c.variant == "curl_origin" for c in curls)
    assert all(NAME.match(n) for n in single.names)
    # with the object origin where the 4-keypoint scene has kp1, the keypoint-free curl moves
    # the EE exactly as curl(-x_obj)@kp1 does
    state, targets = _simple_scene()
    expected, _ = _one(keypoints_axes_set("door_open"), "curl(-x_obj)@kp1", state, targets)
    with_origin = Targets(targets.keypoints[:, :1], targets.axes, origin=torch.tensor([[0.0, 0.2, 0.0]]))
    dx, dR = _one(single, "curl(-x_obj)", state, with_origin)
    torch.testing.assert_close(dx, expected)
    assert dx[0, 2] > 0 and dR.abs().max() == 0
    with pytest.raises(ValueError, match="origin"):
        _one(single, "curl(-x_obj)", state, Targets(targets.keypoints[:, :1], targets.axes))


def test_bad_specs_and_sets_raise():
    with pytest.raises(ValueError, match="needs keypoint"):
        ControllerSpec(Kind.POSITION)
    with pytest.raises(ValueError, match="takes no keypoint"):
        ControllerSpec(Kind.ROTATION, keypoint=0, axis=Axis("obj", 0), ee_axis=Axis("ee", 2))
    with pytest.raises(ValueError, match="EE axis"):
        ControllerSpec(Kind.ROTATION, axis=Axis("obj", 0), ee_axis=Axis("w", 2))
    with pytest.raises(ValueError, match="sign is irrelevant"):
        ControllerSpec(Kind.POSITION, keypoint=0, axis=-Axis("obj", 0))
    with pytest.raises(ValueError, match="allowed"):
        Axis("obj", 3)
    with pytest.raises(ValueError, match="unique"):
        spec = ControllerSpec(Kind.GRIPPER, gripper=GRIPPER_OPEN)
        ControllerSet("custom", "door_open", (spec, spec), 4)
    with pytest.raises(ValueError, match="allowed"):
        controller_set("everything", "door_open")
    with pytest.raises(ValueError, match="unknown task"):
        manual_set("juggling")
    with pytest.raises(ValueError, match="valid names"):
        keypoints_axes_set("door_open").index("pos(err)@kp9")


def test_named_controllers_cover_every_set():
    for task in TASKS:
        names = named_controllers(task)
        for kind in SET_KINDS:
            assert set(controller_set(kind, task).names) <= set(names)


# ----------------------------------------------------------------------------- evaluation


def _scene(batch, k, seed=0, degenerate=False):
    """Random EE states and targets in the base frame; ``degenerate`` puts the EE exactly on
    keypoint 0, with zero force and the object axes equal to the EE axes."""
    g = torch.Generator().manual_seed(seed)
    obj = axis_angle_to_matrix(torch.randn(batch, 3, generator=g))
    R = obj.clone() if degenerate else axis_angle_to_matrix(torch.randn(batch, 3, generator=g))
    kp = 0.3 * torch.randn(batch, k, 3, generator=g)
    x = kp[:, 0].clone() if degenerate else 0.3 * torch.randn(batch, 3, generator=g)
    f = torch.zeros(batch, 3) if degenerate else 20 * torch.randn(batch, 3, generator=g)
    return EEState(x, R, f), Targets(kp, candidate_axes(obj))


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("kind", SET_KINDS)
@pytest.mark.parametrize("degenerate", [False, True])
def test_every_controller_evaluates_without_nan(task, kind, degenerate):
    s = controller_set(kind, task)
    state, targets = _scene(3, s.num_keypoints, seed=1, degenerate=degenerate)
    for c in range(len(s)):
        plan = ControllerPlan(s.controllers, np.full((3, 1), c), "cpu")
        dx, dR = plan.evaluate(state, targets)
        assert dx.shape == dR.shape == (3, 3)
        assert torch.isfinite(dx).all() and torch.isfinite(dR).all(), s.names[c]


@pytest.mark.parametrize("task", TASKS)
def test_batch_of_different_controllers_matches_one_by_one(task):
    s = keypoints_axes_set(task)
    n = len(s)
    rng = np.random.default_rng(0)
    idx = np.stack([rng.permutation(n), rng.integers(0, n + 1, n)], axis=1)  # level 2 may be none
    state, targets = _scene(n, s.num_keypoints, seed=2)
    dx, dR = ControllerPlan(s.controllers, idx, "cpu").evaluate(state, targets)
    for b in range(n):
        one_state = EEState(state.position[b : b + 1], state.rotation[b : b + 1], state.force[b : b + 1])
        one_targets = Targets(targets.keypoints[b : b + 1], targets.axes[b : b + 1])
        dx1, dR1 = ControllerPlan(s.controllers, idx[b : b + 1], "cpu").evaluate(one_state, one_targets)
        torch.testing.assert_close(dx[b : b + 1], dx1, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(dR[b : b + 1], dR1, atol=1e-6, rtol=1e-5)


def _one(set_, name, state, targets, second=None):
    names = [name] if second is None else [name, second]
    return ControllerPlan(set_.controllers, np.array([set_.indices(names)]), "cpu").evaluate(state, targets)


def _simple_scene():
    """EE at the origin, keypoints on the axes, object frame = world frame, no contact."""
    kp = torch.tensor([[[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3], [0.1, 0.1, 0.1]]])
    return EEState(torch.zeros(1, 3), torch.eye(3)[None], torch.zeros(1, 3)), Targets(kp, candidate_axes(torch.eye(3)[None]))


def test_laws_point_the_documented_way():
    door = keypoints_axes_set("door_open")
    state, targets = _simple_scene()
    dx, dR = _one(door, "pos(err)@kp3", state, targets)
    torch.testing.assert_close(dx, torch.tensor([[0.1, 0.1, 0.1]]))
    assert dR.abs().max() == 0
    dx, _ = _one(door, "force(-x_obj)", state, targets)  # free space: moves along -x at k_f f_d
    g = door[door.index("force(-x_obj)")].gains
    torch.testing.assert_close(dx, torch.tensor([[-g.k_f * g.f_d, 0.0, 0.0]]))
    dx, _ = _one(door, "force(z_obj)@kp2", state, targets)  # toward kp2's plane (z = 0.3 > 0)
    assert dx[0, 2] > 0 and dx[0, :2].abs().max() < 1e-9
    dx, _ = _one(door, "force(z_obj)@kp0", state, targets)  # already in kp0's plane: no force
    assert dx.abs().max() < 1e-9
    # curl about -x through kp1 = (0, 0.2, 0): from the EE at (0, 0, 0), r = (0, -0.2, 0);
    # a right-hand turn about -x moves it toward +z
    dx, _ = _one(door, "curl(-x_obj)@kp1", state, targets)
    assert dx[0, 2] > 0 and abs(dx[0, 0]) < 1e-9
    # EE z (= world z) onto -y: rotation about +x by +pi/2
    _, dR = _one(door, "rot(z_ee->-y_obj)", state, targets)
    torch.testing.assert_close(dR, torch.tensor([[math.pi / 2, 0.0, 0.0]]))
    button = keypoints_axes_set("button_press")
    dx, _ = _one(button, "pos(y_obj)@kp1", state, targets)
    torch.testing.assert_close(dx, torch.tensor([[0.0, 0.2, 0.0]]))


def test_lower_level_acts_in_the_null_space_of_the_higher():
    door = keypoints_axes_set("door_open")
    state, targets = _simple_scene()
    dx, _ = _one(door, "force(-x_obj)", state, targets, second="pos(err)@kp3")
    g = door[door.index("force(-x_obj)")].gains
    torch.testing.assert_close(dx, torch.tensor([[-g.k_f * g.f_d, 0.1, 0.1]]))
    dx_none, _ = _one(door, "pos(err)@kp3", state, targets, second="none")
    dx_one, _ = _one(door, "pos(err)@kp3", state, targets)
    torch.testing.assert_close(dx_none, dx_one)


def test_gripper_controllers_set_a_persistent_target():
    door = keypoints_axes_set("door_open")
    idx = np.array([door.indices(["gripper(close)", "gripper(open)"]), door.indices(["pos(err)@kp0", "gripper(open)"])])
    plan = ControllerPlan(door.controllers, idx, "cpu")
    previous = torch.zeros(2, 1)
    command = plan.gripper_command(previous)
    # env 0: the higher-priority gripper controller wins; env 1: its only gripper controller
    assert command[:, 0].tolist() == [GRIPPER_CLOSED, GRIPPER_OPEN]
    assert previous.abs().max() == 0  # returned, not written into the previous target
    # a plan without gripper controllers keeps the previous target
    keep = ControllerPlan(door.controllers, np.array([door.indices(["pos(err)@kp0", "none"])]), "cpu")
    held = command[:1]
    assert keep.gripper_command(held) is held
    assert not plan.needs_force and plan.needs_targets
