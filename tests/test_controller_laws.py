"""The table of law classes (controllers.laws): every controller of every set has a law, each
law class reads its inputs from the right place (keypoints, candidate-axis columns, signs,
gains) and returns what the pure function of controllers.math returns for them."""

import numpy as np
import pytest
import torch

from tac_maniskill.controllers import (
    LAWS,
    SET_KINDS,
    TASKS,
    Axis,
    ControllerPlan,
    ControllerSpec,
    EEState,
    Gains,
    Kind,
    Targets,
    axis_angle_to_matrix,
    candidate_axes,
    controller_set,
    curl_attractor,
    force_admittance,
    force_attractor,
    keypoints_axes_set,
    law_for,
    position_attractor,
    rotation_alignment,
)
from tac_maniskill.controllers.laws import (
    CurlOriginLaw,
    ForceAttractorLaw,
    GripperLaw,
    PositionAxisLaw,
    PositionErrorLaw,
    RotationLaw,
)


def _scene(batch=4, k=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    obj = axis_angle_to_matrix(torch.randn(batch, 3, generator=g))
    state = EEState(0.3 * torch.randn(batch, 3, generator=g), axis_angle_to_matrix(torch.randn(batch, 3, generator=g)),
                    20 * torch.randn(batch, 3, generator=g))
    targets = Targets(0.3 * torch.randn(batch, k, 3, generator=g), candidate_axes(obj), origin=0.2 * torch.randn(batch, 3, generator=g))
    return state, targets, obj


def test_every_controller_of_every_set_has_a_law_keyed_by_its_variant():
    assert set(LAWS) == {"pos_err", "pos_axis", "curl", "curl_origin", "force", "force_kp", "rot", "gripper"}
    for key, law in LAWS.items():
        assert law.variant == key and law.output in ("translation", "rotation", "gripper")
    for task in TASKS:
        for kind in SET_KINDS:
            for spec in controller_set(kind, task):
                law = law_for(spec)
                assert law is LAWS[spec.variant]
                assert (law.output == "rotation") == spec.rotates and (law.output == "translation") == spec.translates
                assert law.uses_keypoint == (spec.keypoint is not None)
    assert law_for(keypoints_axes_set("door_open", num_keypoints=1)[keypoints_axes_set("door_open", num_keypoints=1).index("curl(-x_obj)")]) is CurlOriginLaw


def test_a_law_reads_signed_candidate_axes_from_the_columns():
    state, targets, obj = _scene()
    rows = slice(None)
    for axis, expected in ((Axis("w", 2), torch.tensor([0.0, 0.0, 1.0]).expand(4, 3)), (-Axis("obj", 1), -obj[:, :, 1])):
        spec = ControllerSpec(Kind.FORCE, axis=axis)
        torch.testing.assert_close(LAWS["force"](rows, [spec], "cpu").axis(targets), expected)


@pytest.mark.parametrize("uniform", [True, False])
def test_each_law_is_its_pure_function(uniform):
    """Uniform: all envs one controller (scalar gains); mixed: two controllers with different
    gains over the envs of one group ((n,) parameters)."""
    state, targets, obj = _scene()
    g1, g2 = Gains(k_p=0.5, f_d=30.0, k_f=1e-4, force_band=0.01, curl_speed=0.02, k_r=0.7), Gains()
    x, f, kp = state.position, state.force, targets.keypoints
    cases = [
        (PositionErrorLaw, lambda g, kk, a: ControllerSpec(Kind.POSITION, keypoint=kk, gains=g),
         lambda g, kk, a: position_attractor(x, kp[:, kk], None)[0] * g.k_p),
        (PositionAxisLaw, lambda g, kk, a: ControllerSpec(Kind.POSITION, keypoint=kk, axis=Axis("obj", a), gains=g),
         lambda g, kk, a: position_attractor(x, kp[:, kk], obj[:, :, a])[0] * g.k_p),
        (ForceAttractorLaw, lambda g, kk, a: ControllerSpec(Kind.FORCE, keypoint=kk, axis=Axis("obj", a), gains=g),
         lambda g, kk, a: force_attractor(x, kp[:, kk], f, g.f_d, obj[:, :, a], g.k_f, g.force_band)[0]),
        (LAWS["force"], lambda g, kk, a: ControllerSpec(Kind.FORCE, axis=-Axis("obj", a), gains=g),
         lambda g, kk, a: force_admittance(f, g.f_d, -obj[:, :, a], g.k_f)[0]),
        (LAWS["curl"], lambda g, kk, a: ControllerSpec(Kind.CURL, keypoint=kk, axis=-Axis("obj", a), gains=g),
         lambda g, kk, a: curl_attractor(x, kp[:, kk], -obj[:, :, a], g.curl_speed)[0]),
        (CurlOriginLaw, lambda g, kk, a: ControllerSpec(Kind.CURL, axis=Axis("obj", a), gains=g),
         lambda g, kk, a: curl_attractor(x, targets.origin, obj[:, :, a], g.curl_speed)[0]),
        (RotationLaw, lambda g, kk, a: ControllerSpec(Kind.ROTATION, axis=-Axis("obj", a), ee_axis=Axis("ee", 2), gains=g),
         lambda g, kk, a: rotation_alignment(state.rotation, torch.tensor([0.0, 0.0, 1.0]).expand(4, 3), -obj[:, :, a]) * g.k_r),
    ]
    for law, make, expected in cases:
        if uniform:
            spec = make(g1, 1, 2)
            specs, want = [spec] * 4, expected(g1, 1, 2)
        else:  # envs 0, 2 the first controller, envs 1, 3 the second
            a, b = make(g1, 0, 0), make(g2, 2, 1)
            specs = [a, b, a, b]
            want = torch.where(torch.tensor([True, False, True, False])[:, None], expected(g1, 0, 0), expected(g2, 2, 1))
        d, _ = law(slice(None) if uniform else torch.arange(4), specs, "cpu").evaluate(state, targets)
        torch.testing.assert_close(d, want, atol=1e-6, rtol=1e-5, msg=law.__name__)


def test_the_plan_groups_by_law_and_reads_gripper_targets_from_the_gripper_law():
    door = keypoints_axes_set("door_open")
    idx = np.array([door.indices(["gripper(open)", "pos(err)@kp0"]), door.indices(["pos(err)@kp1", "gripper(close)"]),
                    door.indices(["rot(z_ee->-y_obj)", "none"])])
    plan = ControllerPlan(door.controllers, idx, "cpu")
    assert [[type(g) for g in level] for level in plan.trans_levels] == [[PositionErrorLaw], [PositionErrorLaw]]
    assert [[type(g) for g in level] for level in plan.rot_levels] == [[RotationLaw]]
    assert plan.needs_rotation and not plan.needs_force
    assert plan.gripper_command(torch.zeros(3, 1))[:, 0].tolist() == [1.0, -1.0, 0.0]
    assert GripperLaw(slice(None), [door[door.index("gripper(close)")]], "cpu").values == [-1.0]
