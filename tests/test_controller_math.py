"""Unit tests for the batched task-axes controller laws and the action conversion."""

import math

import pytest
import torch

from tac_maniskill.controllers import (
    MANISKILL_ROTATION_SIGN,
    EEActionConfig,
    axis_angle_to_matrix,
    curl_attractor,
    ee_delta_to_action,
    euler_angles_to_matrix,
    force_admittance,
    force_attractor,
    null_space_compose,
    null_space_projector,
    position_attractor,
    projection,
    rotation_alignment,
)

BATCHES = [1, 5]
DTYPES = [torch.float32, torch.float64]


def _tol(dtype):
    return 1e-5 if dtype == torch.float32 else 1e-10


def _unit(batch, dtype, seed):
    g = torch.Generator().manual_seed(seed)
    v = torch.randn(batch, 3, generator=g, dtype=torch.float64)
    return (v / v.norm(dim=-1, keepdim=True)).to(dtype)


def _rand(batch, dtype, seed, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return (scale * torch.randn(batch, 3, generator=g, dtype=torch.float64)).to(dtype)


def _rotations(batch, dtype, seed):
    return axis_angle_to_matrix(_rand(batch, torch.float64, seed, scale=1.5)).to(dtype)


def _mv(m, v):
    return (m @ v.unsqueeze(-1)).squeeze(-1)


def _dot(a, b):
    return (a * b).sum(-1)


def _assert_finite(*tensors):
    for t in tensors:
        assert torch.isfinite(t).all()


# ----------------------------------------------------------------------------- projections


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_projection_is_idempotent_and_keeps_the_axis(batch, dtype):
    u = _unit(batch, dtype, 0)
    p = projection(u)
    assert p.shape == (batch, 3, 3)
    torch.testing.assert_close(p @ p, p, atol=_tol(dtype), rtol=0)
    torch.testing.assert_close(_mv(p, u), u, atol=_tol(dtype), rtol=0)


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_null_space_projector_is_idempotent_and_removes_the_axes(batch, dtype, k):
    axes = torch.zeros(batch, k, 3, dtype=dtype)
    for i in range(k):
        axes[:, i] = _rand(batch, dtype, 10 + i)
    n = null_space_projector(axes)
    assert n.shape == (batch, 3, 3)
    torch.testing.assert_close(n @ n, n, atol=_tol(dtype), rtol=0)
    torch.testing.assert_close(n, n.transpose(-1, -2), atol=_tol(dtype), rtol=0)
    for i in range(k):
        assert _mv(n, axes[:, i]).abs().max() < 10 * _tol(dtype)
    # The trace of an orthogonal projector is its rank.
    trace = n.diagonal(dim1=-2, dim2=-1).sum(-1)
    torch.testing.assert_close(trace, torch.full((batch,), 3.0 - k, dtype=dtype))


@pytest.mark.parametrize("dtype", DTYPES)
def test_null_space_projector_ignores_zero_rows_and_merges_parallel_axes(dtype):
    x = torch.tensor([[1.0, 0.0, 0.0]], dtype=dtype)
    expected = null_space_projector(x.unsqueeze(1))
    with_zero = null_space_projector(torch.stack([x, torch.zeros_like(x)], dim=1))
    parallel = null_space_projector(torch.stack([x, -2 * x], dim=1))
    nearly_parallel = null_space_projector(
        torch.stack([x, x + torch.tensor([[0.0, 1e-7, 0.0]], dtype=dtype)], dim=1)
    )
    for n in (with_zero, parallel, nearly_parallel):
        torch.testing.assert_close(n, expected, atol=1e-6, rtol=0)
    all_zero = null_space_projector(torch.zeros(2, 3, 3, dtype=dtype))
    torch.testing.assert_close(all_zero, torch.eye(3, dtype=dtype).expand(2, 3, 3))


# ----------------------------------------------------------------------------- attractors


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_error_axis_attractor_reaches_the_target_and_returns_its_axis(batch, dtype):
    x_c, x_d = _rand(batch, dtype, 1), _rand(batch, dtype, 2)
    dx, axis = position_attractor(x_c, x_d)
    assert dx.shape == axis.shape == (batch, 3)
    torch.testing.assert_close(x_c + dx, x_d)
    torch.testing.assert_close(axis, (x_d - x_c) / (x_d - x_c).norm(dim=-1, keepdim=True))


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_fixed_axis_attractor_moves_only_along_the_axis(batch, dtype):
    x_c, x_d, u = _rand(batch, dtype, 1), _rand(batch, dtype, 2), _unit(batch, dtype, 3)
    dx, axis = position_attractor(x_c, x_d, 2.0 * u)
    torch.testing.assert_close(axis, u)
    assert torch.linalg.cross(dx, u, dim=-1).abs().max() < 10 * _tol(dtype)
    assert _dot(x_c + dx - x_d, u).abs().max() < 10 * _tol(dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_attractor_error_vanishes_at_the_target(dtype):
    x = _rand(5, dtype, 4)
    for u in (None, _unit(5, dtype, 5)):
        dx, axis = position_attractor(x, x.clone(), u)
        _assert_finite(dx, axis)
        assert dx.abs().max() == 0
    _, error_axis = position_attractor(x, x.clone())
    assert error_axis.abs().max() == 0


# ----------------------------------------------------------------------------- curl attractor


def test_curl_attractor_turns_right_handed_about_the_axis():
    x_c = torch.tensor([[0.1, 0.0, 0.3]])
    center = torch.tensor([[0.0, 0.0, 0.0]])
    z = torch.tensor([[0.0, 0.0, 1.0]])
    dx, tangent = curl_attractor(x_c, center, z, speed=0.01)
    torch.testing.assert_close(tangent, torch.tensor([[0.0, 1.0, 0.0]]))
    assert dx[0, 1] > 0.0099 and dx[0, 2] == 0
    dx_neg, _ = curl_attractor(x_c, center, z, speed=-0.01)
    assert dx_neg[0, 1] < -0.0099


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_curl_attractor_moves_tangentially_and_keeps_the_radius(batch, dtype):
    x_c, center, a = _rand(batch, dtype, 6), _rand(batch, dtype, 7), _unit(batch, dtype, 8)
    speed = torch.full((batch,), 0.02, dtype=dtype)
    dx, tangent = curl_attractor(x_c, center, a, speed=speed)
    assert dx.shape == tangent.shape == (batch, 3)

    def radial(p):
        r = p - center
        return r - a * _dot(a, r).unsqueeze(-1)

    r0 = radial(x_c)
    assert _dot(tangent, a).abs().max() < 10 * _tol(dtype)
    assert _dot(tangent, r0).abs().max() < 10 * _tol(dtype)
    assert _dot(dx, a).abs().max() < 10 * _tol(dtype)
    assert (_dot(dx, tangent) > 0).all()
    # Right-hand sense: (r × δx) points along +axis.
    assert (_dot(torch.linalg.cross(r0, dx, dim=-1), a) > 0).all()
    torch.testing.assert_close(radial(x_c + dx).norm(dim=-1), r0.norm(dim=-1))


def test_curl_attractor_pulls_toward_the_target_radius_and_is_finite_on_the_axis():
    center = torch.zeros(2, 3)
    z = torch.tensor([[0.0, 0.0, 1.0]]).expand(2, 3)
    x_c = torch.tensor([[0.1, 0.0, 0.0], [0.3, 0.0, 0.0]])
    dx, _ = curl_attractor(x_c, center, z, speed=0.0, radius=0.2, k_radial=0.5)
    torch.testing.assert_close(dx, torch.tensor([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]]))
    dx_axis, tangent_axis = curl_attractor(torch.zeros(2, 3), center, z, speed=0.01, radius=0.1)
    _assert_finite(dx_axis, tangent_axis)
    torch.testing.assert_close(dx_axis.norm(dim=-1), torch.full((2,), 0.1))
    assert _dot(dx_axis, z).abs().max() == 0


# ----------------------------------------------------------------------------- force law


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_force_law_pushes_along_u_without_contact_and_stops_at_target(batch, dtype):
    u = _unit(batch, dtype, 9)
    k_f, f_d = 1e-3, 5.0
    dx, axis, _ = force_admittance(torch.zeros(batch, 3, dtype=dtype), f_d, u, k_f)
    torch.testing.assert_close(axis, u)
    torch.testing.assert_close(dx, k_f * f_d * u)
    assert (_dot(dx, u) > 0).all()

    sideways = torch.linalg.cross(u, _unit(batch, dtype, 10), dim=-1)
    at_target, _, _ = force_admittance(f_d * u + 3.0 * sideways, f_d, u, k_f)
    assert at_target.abs().max() < 10 * _tol(dtype)

    pulling, _, _ = force_admittance(torch.zeros(batch, 3, dtype=dtype), -f_d, u, k_f)
    assert (_dot(pulling, u) < 0).all()


def test_force_law_integral_accumulates_and_is_clipped():
    u = torch.tensor([[0.0, 0.0, 1.0]])
    f_c = torch.zeros(1, 3)
    state = None
    for _ in range(3):
        dx, _, state = force_admittance(
            f_c, 4.0, u, k_f=0.0, integral_state=state, k_i=1e-3, i_clip=10.0
        )
    torch.testing.assert_close(state, torch.tensor([[0.0, 0.0, 10.0]]))
    torch.testing.assert_close(dx, torch.tensor([[0.0, 0.0, 0.01]]))


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_force_attractor_pushes_toward_the_plane_and_fades_within_the_band(batch, dtype):
    u = _unit(batch, dtype, 11)
    x_d = _rand(batch, dtype, 12, 0.3)
    free = torch.zeros(batch, 3, dtype=dtype)
    k_f, f_d, band = 1e-3, 5.0, 0.02
    far = x_d - 0.1 * u  # 10 cm before the plane: the full force, toward the plane (+u)
    dx, axis = force_attractor(far, x_d, free, f_d, u, k_f, band)
    torch.testing.assert_close(axis, u)
    torch.testing.assert_close(dx, k_f * f_d * u)
    beyond = x_d + 0.1 * u  # behind it: back toward the plane, the axis sign does not matter
    dx_back, _ = force_attractor(beyond, x_d, free, f_d, -u, k_f, band)
    torch.testing.assert_close(dx_back, -k_f * f_d * u)
    near = x_d - 0.25 * band * u  # inside the band: a quarter of the force
    dx_near, _ = force_attractor(near, x_d, free, f_d, u, k_f, band)
    torch.testing.assert_close(dx_near, 0.25 * k_f * f_d * u, atol=_tol(dtype), rtol=1e-4)
    sideways = x_d + 0.05 * torch.linalg.cross(u, _unit(batch, dtype, 13), dim=-1)  # in the plane: no force, no motion
    dx_in, _ = force_attractor(sideways, x_d, free, f_d, u, k_f, band)
    assert dx_in.abs().max() < 10 * _tol(dtype)
    # per-env gains as (B,) tensors give what each env's scalars give
    f_each = torch.linspace(1.0, 5.0, batch, dtype=dtype)
    band_each = torch.linspace(0.01, 0.05, batch, dtype=dtype)
    dx_each, _ = force_attractor(near, x_d, free, f_each, u, k_f, band_each)
    for b in range(batch):
        one, _ = force_attractor(near[b : b + 1], x_d[b : b + 1], free[b : b + 1], float(f_each[b]), u[b : b + 1], k_f, float(band_each[b]))
        torch.testing.assert_close(dx_each[b : b + 1], one)
    # in contact: the admittance of the saturated target force
    f_c = _rand(batch, dtype, 14, 3.0)
    dx_c, _ = force_attractor(far, x_d, f_c, f_d, u, k_f, band)
    torch.testing.assert_close(dx_c, force_admittance(f_c, f_d, u, k_f)[0])


# ----------------------------------------------------------------------------- rotation


def test_rotation_alignment_axis_and_angle_for_a_known_case():
    eye = torch.eye(3).unsqueeze(0)
    d_r = rotation_alignment(eye, torch.tensor([[0.0, 0.0, 1.0]]), torch.tensor([[1.0, 0.0, 0.0]]))
    torch.testing.assert_close(d_r, torch.tensor([[0.0, math.pi / 2, 0.0]]))


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_rotation_alignment_rotates_the_ee_axis_onto_the_target(batch, dtype):
    R_c, u, r_d = _rotations(batch, dtype, 11), _unit(batch, dtype, 12), _unit(batch, dtype, 13)
    d_r = rotation_alignment(R_c, u, r_d)
    assert d_r.shape == (batch, 3)
    current = _mv(R_c, u)
    torch.testing.assert_close(d_r.norm(dim=-1), torch.acos(_dot(current, r_d).clamp(-1, 1)))
    assert _dot(d_r, current).abs().max() < 10 * _tol(dtype)
    torch.testing.assert_close(_mv(axis_angle_to_matrix(d_r), current), r_d, atol=1e-5, rtol=0)


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_rotation_alignment_is_zero_when_aligned_and_finite_when_antiparallel(batch, dtype):
    R_c, u = _rotations(batch, dtype, 14), _unit(batch, dtype, 15)
    current = _mv(R_c, u)
    assert rotation_alignment(R_c, u, current).abs().max() < 10 * _tol(dtype)

    flipped = rotation_alignment(R_c, u, -current)
    _assert_finite(flipped)
    torch.testing.assert_close(flipped.norm(dim=-1), torch.full((batch,), math.pi, dtype=dtype))
    assert _dot(flipped, current).abs().max() < 10 * _tol(dtype)
    torch.testing.assert_close(flipped, rotation_alignment(R_c, u, -current))
    turned = _mv(axis_angle_to_matrix(flipped), current)
    torch.testing.assert_close(turned, -current, atol=1e-5, rtol=0)


# ----------------------------------------------------------------------------- composition


def _levels(batch, dtype):
    x_c = _rand(batch, dtype, 20)
    dx0, a0 = position_attractor(x_c, _rand(batch, dtype, 21))
    no_contact = torch.zeros(batch, 3, dtype=dtype)
    dx1, a1, _ = force_admittance(no_contact, 5.0, _unit(batch, dtype, 22), 1e-2)
    dx2, a2 = position_attractor(x_c, _rand(batch, dtype, 23), _unit(batch, dtype, 24))
    return torch.stack([dx0, dx1, dx2], 1), torch.stack([a0, a1, a2], 1)


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_lower_levels_have_no_component_along_higher_level_axes(batch, dtype):
    translations, axes = _levels(batch, dtype)
    no_rot = torch.zeros_like(translations)
    full, rot = null_space_compose(translations, axes, no_rot)
    assert full.shape == rot.shape == (batch, 3)
    assert rot.abs().max() == 0

    only_top = torch.tensor([True, False, False]).expand(batch, 3)
    top_two = torch.tensor([True, True, False]).expand(batch, 3)
    top, _ = null_space_compose(translations, axes, no_rot, active=only_top)
    torch.testing.assert_close(top, translations[:, 0])
    below_top = full - top
    assert _dot(below_top, axes[:, 0]).abs().max() < 10 * _tol(dtype)
    level_2 = full - null_space_compose(translations, axes, no_rot, active=top_two)[0]
    assert _dot(level_2, axes[:, 0]).abs().max() < 10 * _tol(dtype)
    assert _dot(level_2, axes[:, 1]).abs().max() < 10 * _tol(dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_none_and_inactive_levels_contribute_nothing(dtype):
    translations, axes = _levels(5, dtype)
    no_rot = torch.zeros_like(translations)
    with_none, axes_none = translations.clone(), axes.clone()
    with_none[:, 1] = 0.0
    axes_none[:, 1] = 0.0
    skip_middle = torch.tensor([True, False, True]).expand(5, 3)
    masked, _ = null_space_compose(translations, axes, no_rot, active=skip_middle)
    torch.testing.assert_close(null_space_compose(with_none, axes_none, no_rot)[0], masked)
    n0 = null_space_projector(axes[:, :1])
    torch.testing.assert_close(masked, translations[:, 0] + _mv(n0, translations[:, 2]))


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_second_rotation_acts_in_the_null_space_of_the_first(batch, dtype):
    zeros = torch.zeros(batch, 3, dtype=dtype)
    r1, r2 = 0.3 * _rand(batch, dtype, 30), 0.3 * _rand(batch, dtype, 31)
    rotations = torch.stack([zeros, r1, r2], 1)
    no_motion = torch.zeros_like(rotations)
    dx, d_r = null_space_compose(no_motion, no_motion, rotations)
    assert dx.abs().max() == 0
    a = r1 / r1.norm(dim=-1, keepdim=True)
    expected = r1 + r2 - a * _dot(a, r2).unsqueeze(-1)
    torch.testing.assert_close(d_r, expected)
    torch.testing.assert_close(_dot(d_r, a), r1.norm(dim=-1))


@pytest.mark.parametrize("dtype", DTYPES)
def test_composition_is_finite_with_zero_errors_and_parallel_axes(dtype):
    u = _unit(5, dtype, 40)
    translations = torch.stack([torch.zeros_like(u), 0.1 * u, -0.2 * u], 1)
    axes = torch.stack([torch.zeros_like(u), u, u], 1)
    rotations = torch.stack([0.2 * u, -0.1 * u, torch.zeros_like(u)], 1)
    dx, d_r = null_space_compose(translations, axes, rotations)
    _assert_finite(dx, d_r)
    torch.testing.assert_close(dx, 0.1 * u)
    torch.testing.assert_close(d_r, 0.2 * u)


# ----------------------------------------------------------------------------- action conversion


@pytest.mark.parametrize("batch", BATCHES)
def test_action_caps_translation_and_keeps_its_direction(batch):
    dx = _rand(batch, torch.float32, 50, scale=0.5)
    d_r = _rand(batch, torch.float32, 51, scale=2.0)
    gains = EEActionConfig()
    action = ee_delta_to_action(dx, d_r, torch.linspace(-3, 3, batch), gains)
    assert action.shape == (batch, 7) and action.dtype == torch.float32
    assert action.abs().max() <= 1.0
    commanded = action[:, :3] * gains.translation_scale
    torch.testing.assert_close(commanded.norm(dim=-1), torch.full((batch,), gains.max_translation))
    cos = _dot(commanded, dx) / (commanded.norm(dim=-1) * dx.norm(dim=-1))
    torch.testing.assert_close(cos, torch.ones(batch))
    assert action[:, 6].abs().max() <= 1.0


def test_action_passes_small_steps_unchanged_and_applies_the_gains():
    dx = torch.tensor([[0.01, -0.02, 0.005]])
    action = ee_delta_to_action(dx, torch.zeros(1, 3), -1.0)
    torch.testing.assert_close(action, torch.tensor([[0.1, -0.2, 0.05, 0.0, 0.0, 0.0, -1.0]]))
    doubled = ee_delta_to_action(dx, torch.zeros(1, 3), 1.0, EEActionConfig(translation_gain=2.0))
    torch.testing.assert_close(doubled[:, :3], 2 * action[:, :3])
    assert doubled[0, 6] == 1.0


def test_action_keeps_the_unit_box_when_the_cap_exceeds_the_action_range():
    gains = EEActionConfig(max_translation=0.5)
    action = ee_delta_to_action(torch.tensor([[0.3, 0.15, 0.0]]), torch.zeros(1, 3), 1.0, gains)
    torch.testing.assert_close(action[:, :3], torch.tensor([[1.0, 0.5, 0.0]]))


def test_action_rotation_reproduces_the_requested_rotation_with_the_sign_constant():
    gains = EEActionConfig()
    d_r = torch.tensor([[0.02, -0.05, 0.04], [0.0, 0.0, 0.05], [0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    action = ee_delta_to_action(torch.zeros(4, 3), d_r, 1.0, gains)
    assert action[:, 3:6].norm(dim=-1).max() <= 1.0 + 1e-6
    assert MANISKILL_ROTATION_SIGN == -1.0
    torch.testing.assert_close(action[1, 3:6], torch.tensor([0.0, 0.0, -0.5]))
    euler = action[:, 3:6] * gains.rotation_sign * gains.rotation_scale
    applied = euler_angles_to_matrix(euler, "XYZ")
    capped = d_r.clone()
    capped[3] = torch.tensor([gains.max_rotation, 0.0, 0.0])
    torch.testing.assert_close(applied, axis_angle_to_matrix(capped), atol=1e-6, rtol=0)


def test_rotvec_to_matrix_matches_the_quaternion_route_and_is_exact_at_zero():
    from tac_maniskill.controllers.math import axis_angle_to_matrix, rotvec_to_matrix

    g = torch.Generator().manual_seed(0)
    v = torch.randn(64, 3, generator=g, dtype=torch.float64) * 1.5
    v[0] = 0.0
    v[1] = torch.tensor([1e-6, -2e-6, 5e-7], dtype=torch.float64)
    v[2] = torch.tensor([0.0, 0.0, torch.pi], dtype=torch.float64)
    r = rotvec_to_matrix(v)
    assert torch.allclose(r, axis_angle_to_matrix(v), atol=1e-9)
    assert torch.allclose(r[0], torch.eye(3, dtype=torch.float64))
    assert torch.allclose(r @ r.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(64, 3, 3), atol=1e-9)
    assert torch.isfinite(rotvec_to_matrix(torch.zeros(2, 3))).all()
