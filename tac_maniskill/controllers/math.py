"""Batched task-axes controller laws (Sharma & Kroemer, ICRA 2021, section IV).

Every function takes a leading batch dimension ``B`` and works in float32 or float64. All
vectors are expressed in the robot base (root) frame unless a docstring says otherwise;
positions are in metres, forces in newtons, angles in radians. The translation outputs
``δx`` are per-control-step displacement targets for the end-effector (EE), the rotation
outputs ``δR`` are per-step axis-angle vectors (axis times angle) in the base frame.

No function returns NaN, including at zero error and with parallel or antiparallel axes:
degenerate directions become zero vectors (or a deterministic perpendicular where a
direction is required).

Rotation conversions are ManiSkill's own (``mani_skill.utils.geometry.rotation_conversions``,
quaternions ``wxyz``) and are re-exported here.
"""

from __future__ import annotations

from typing import Optional, Union

import torch
from mani_skill.utils.geometry.rotation_conversions import (
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    euler_angles_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler_angles,
    matrix_to_quaternion,
    quaternion_multiply,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
)

__all__ = [
    "EPS",
    "safe_normalize",
    "any_perpendicular",
    "projection",
    "null_space_projector",
    "position_attractor",
    "curl_attractor",
    "force_admittance",
    "force_attractor",
    "rotation_alignment",
    "null_space_compose",
    "axis_angle_to_matrix",
    "axis_angle_to_quaternion",
    "euler_angles_to_matrix",
    "matrix_to_axis_angle",
    "matrix_to_euler_angles",
    "matrix_to_quaternion",
    "quaternion_multiply",
    "quaternion_to_axis_angle",
    "quaternion_to_matrix",
]

EPS = 1e-6
"""Norm below which a vector counts as zero (metres, newtons or dimensionless)."""

Scalar = Union[float, torch.Tensor]


def _batch_scalar(value: Scalar, like: torch.Tensor) -> Union[float, torch.Tensor]:
    """``value`` (float, (), (B,) or (B, 1)) as something that broadcasts against (B, k)
    tensors like ``like``: a Python number is returned as it is (no tensor to build on the
    hot path), a tensor as (B, 1) with ``like``'s dtype/device."""
    if isinstance(value, (int, float)):
        return float(value)
    t = torch.as_tensor(value, dtype=like.dtype, device=like.device)
    if t.dim() == 0:
        return t.expand(like.shape[0], 1)
    return t.reshape(like.shape[0], 1)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise dot product of (B, 3) tensors, shape (B, 1)."""
    return (a * b).sum(dim=-1, keepdim=True)


def rotvec_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) of axis-angle vectors (B, 3), radians (Rodrigues' formula).

    Same result as ``axis_angle_to_matrix`` (via quaternions) at a fraction of its cost on the
    wrapper's hot path; exact at zero angle (Taylor terms below 1e-4 rad).
    """
    theta2 = (v * v).sum(dim=-1)
    theta = theta2.sqrt()
    small = theta < 1e-4
    safe = torch.where(small, torch.ones_like(theta), theta)
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(safe) / safe)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(safe)) / (safe * safe))
    zero = torch.zeros_like(v[..., 0])
    x, y, z = v.unbind(-1)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*v.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand_as(k)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def safe_normalize(v: torch.Tensor, eps: float = EPS) -> torch.Tensor:
    """``v / ‖v‖`` along the last dimension; vectors shorter than ``eps`` map to zero."""
    norm = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return torch.where(norm > eps, v / norm.clamp_min(eps), torch.zeros_like(v))


def any_perpendicular(v: torch.Tensor) -> torch.Tensor:
    """A deterministic unit vector perpendicular to each row of ``v`` (B, 3).

    Crosses ``v`` with the base axis along which ``v`` has its smallest absolute component,
    so the result is well conditioned. Zero rows give zero vectors.
    """
    basis = torch.zeros_like(v)
    basis.scatter_(-1, v.abs().argmin(dim=-1, keepdim=True), 1.0)
    return safe_normalize(torch.linalg.cross(v, basis, dim=-1))


def projection(u: torch.Tensor) -> torch.Tensor:
    """Projection onto the axis ``u``: ``P(u) = u uᵀ``.

    Args:
        u: (B, 3) unit axes (dimensionless, base frame). A zero row gives the zero matrix.

    Returns:
        (B, 3, 3) projection matrices.
    """
    return u.unsqueeze(-1) * u.unsqueeze(-2)


def null_space_projector(axes: torch.Tensor, rtol: float = 1e-4) -> torch.Tensor:
    """Projector onto the null space of stacked axes: ``N = I − A⁺A``.

    ``A⁺A`` is the orthogonal projector onto the span of the rows of ``A``, so ``N`` removes
    every component along the given axes. Non-zero rows are normalised first, so that the
    rank cut-off ``rtol`` (relative to the largest singular value) treats nearly parallel
    axes as one axis instead of amplifying their tiny difference; zero rows (unused levels)
    contribute nothing.

    Args:
        axes: (B, k, 3) axes in the base frame; ``k`` may be 0.
        rtol: relative singular-value threshold passed to ``torch.linalg.pinv``.

    Returns:
        (B, 3, 3) symmetric idempotent projectors (the identity when no axis is given).
    """
    batch = axes.shape[0]
    eye = torch.eye(3, dtype=axes.dtype, device=axes.device).expand(batch, 3, 3)
    if axes.shape[1] == 0:
        return eye.clone()
    a = safe_normalize(axes)
    return eye - torch.linalg.pinv(a, rtol=rtol) @ a


def position_attractor(
    x_c: torch.Tensor, x_d: torch.Tensor, u: Optional[torch.Tensor] = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Position attractor ``δx = P(u)(x_d − x_c)``.

    Args:
        x_c: (B, 3) current EE position, metres, base frame.
        x_d: (B, 3) target position, metres, base frame.
        u: (B, 3) fixed axis (normalised here; sign irrelevant), or None for the error axis
            ``(x_d − x_c)/‖x_d − x_c‖``, in which case ``δx = x_d − x_c``.

    Returns:
        ``(δx, axis)``: (B, 3) translation in metres and the (B, 3) unit axis used, which is
        the zero vector for the error axis at zero error (then the level constrains nothing
        during composition).
    """
    error = x_d - x_c
    if u is None:
        return error, safe_normalize(error)
    axis = safe_normalize(u)
    return axis * _dot(axis, error), axis


def curl_attractor(
    x_c: torch.Tensor,
    center: torch.Tensor,
    axis: torch.Tensor,
    speed: Scalar,
    radius: Optional[Scalar] = None,
    k_radial: Scalar = 1.0,
    max_angle: float = torch.pi / 4,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Curl attractor: circles the EE about the line through ``center`` along ``axis``.

    With ``r = x_c − center`` split into its axial part and its radial part ``ρ e_r``
    (``ρ ≥ 0``, ``e_r`` unit, perpendicular to the axis), the tangent is ``t = a × e_r``,
    so positive ``speed`` is a right-hand rotation about ``axis``. The EE moves along the
    chord of an arc of length ``speed`` (angle ``φ = speed/ρ``, clipped to ``±max_angle``)::

        δx = ρ (sin φ · t − (1 − cos φ) · e_r) + k_radial (radius − ρ) · e_r

    The chord keeps the current radius exactly (no outward drift from stepping along the
    tangent); the second term attracts the EE to ``radius`` (omitted when ``radius`` is
    None). There is no axial motion. On the axis itself (``ρ = 0``) the tangent motion is
    zero and ``e_r`` is a deterministic perpendicular of ``axis``.

    Args:
        x_c: (B, 3) EE position, metres, base frame.
        center: (B, 3) a point on the rotation line, metres, base frame.
        axis: (B, 3) direction of the rotation line (normalised here).
        speed: arc length per control step, metres (float or (B,)); sign = direction.
        radius: target distance from the line, metres (float or (B,)), or None to keep the
            current one.
        k_radial: radial gain (dimensionless, per step).
        max_angle: largest angle swept per step, radians.

    Returns:
        ``(δx, tangent)``: (B, 3) translation in metres and the (B, 3) unit tangent ``t``.
    """
    a = safe_normalize(axis)
    r = x_c - center
    r_perp = r - a * _dot(a, r)
    rho = torch.linalg.vector_norm(r_perp, dim=-1, keepdim=True)
    on_axis = rho <= EPS
    e_r = torch.where(on_axis, any_perpendicular(a), r_perp / rho.clamp_min(EPS))
    tangent = torch.linalg.cross(a, e_r, dim=-1)

    phi = (_batch_scalar(speed, x_c) / rho.clamp_min(EPS)).clamp(-max_angle, max_angle)
    delta = rho * (torch.sin(phi) * tangent - (1.0 - torch.cos(phi)) * e_r)
    if radius is not None:
        delta = delta + _batch_scalar(k_radial, x_c) * (_batch_scalar(radius, x_c) - rho) * e_r
    return delta, tangent


def force_admittance(
    f_c: torch.Tensor,
    f_d_magnitude: Scalar,
    u: torch.Tensor,
    k_f: Scalar,
    integral_state: Optional[torch.Tensor] = None,
    k_i: Scalar = 0.0,
    i_clip: float = 50.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Force controller as an admittance law for a position-controlled arm.

    Sign convention: ``f_c`` is the force the EE *exerts on the environment*, i.e. minus the
    contact force the EE receives. ManiSkill's ``robot.get_net_contact_forces(links)``
    reports the force a link receives (fingers pressed down on the table read +z), so
    ``f_c = −get_net_contact_forces(...).sum(links)``. With the target force ``f_d·u``::

        e      = P(u)(f_d·u − f_c)                 (newtons)
        I'     = clip_norm(I + e, i_clip)          (newton·steps)
        δx     = k_f·e + k_i·P(u)·I'               (metres)

    so with no contact and ``f_d > 0`` the EE moves along +u (to push along u), and once it
    pushes with ``f_d`` along u the proportional term vanishes. Only the component along
    ``u`` is controlled; the integral is projected onto the current ``u`` when used.

    Args:
        f_c: (B, 3) force the EE exerts, newtons, base frame.
        f_d_magnitude: target force along ``u``, newtons (float or (B,)); negative pulls.
        u: (B, 3) force axis (normalised here).
        k_f: admittance gain, metres per newton per control step.
        integral_state: (B, 3) accumulated error, or None to start from zero.
        k_i: integral gain, metres per newton-step.
        i_clip: bound on the integral's norm, newton-steps.

    Returns:
        ``(δx, u, new_integral_state)``: (B, 3) translation in metres, the (B, 3) unit axis
        used, and the (B, 3) updated integral.
    """
    axis = safe_normalize(u)
    target = _batch_scalar(f_d_magnitude, f_c) * axis
    error = axis * _dot(axis, target - f_c)
    if integral_state is None:
        integral_state = torch.zeros_like(error)
    integral = integral_state + error
    norm = torch.linalg.vector_norm(integral, dim=-1, keepdim=True)
    integral = integral * (i_clip / norm.clamp_min(i_clip))
    delta = _batch_scalar(k_f, f_c) * error + _batch_scalar(k_i, f_c) * axis * _dot(axis, integral)
    return delta, axis, integral


def force_attractor(
    x_c: torch.Tensor,
    x_d: torch.Tensor,
    f_c: torch.Tensor,
    f_d: Scalar,
    u: torch.Tensor,
    k_f: Scalar,
    band: Scalar,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Force attractor: :func:`force_admittance` toward the target force ``f·u`` with

        f = f_d · clip(uᵀ(x_d − x_c) / band, −1, 1)

    i.e. ``f_d`` along ±u *toward the plane through x_d normal to u*, fading linearly to zero
    within ``band`` of it (no chatter at the plane). In free space the EE moves to that plane at
    up to ``k_f·f_d`` per step; in contact it pushes with up to ``f_d``.

    Args:
        x_c: (B, 3) EE position, metres, base frame.
        x_d: (B, 3) a point of the target plane (the keypoint), metres, base frame.
        f_c: (B, 3) force the EE exerts, newtons, base frame (see :func:`force_admittance`).
        f_d: largest target force, newtons (float or (B,)).
        u: (B, 3) unit force axis (the plane's normal; its sign does not matter).
        k_f: admittance gain, metres per newton per control step (float or (B,)).
        band: distance over which the target force ramps from ``f_d`` to zero, metres
            (float, (B,) or (B, 1)).

    Returns:
        ``(δx, u)``: (B, 3) translation in metres and the (B, 3) unit axis used.
    """
    distance = ((x_d - x_c) * u).sum(-1, keepdim=True)
    magnitude = _batch_scalar(f_d, x_c) * (distance / _batch_scalar(band, x_c)).clamp(-1.0, 1.0)
    delta, axis, _ = force_admittance(f_c, magnitude, u, k_f)
    return delta, axis


def rotation_alignment(
    R_c: torch.Tensor, u_ee: torch.Tensor, r_d: torch.Tensor
) -> torch.Tensor:
    """Rotation controller aligning the EE axis ``R_c u`` with the target axis ``r_d``.

    ``δR = θ · normalise((R_c u) × r_d)`` with ``θ = acos((R_c u)ᵀ r_d)``, computed as
    ``atan2(‖(R_c u) × r_d‖, (R_c u)ᵀ r_d)`` (same angle, accurate near 0 and π). Zero when
    aligned; when antiparallel the axis is a deterministic perpendicular of ``R_c u`` and the
    angle is π. Rotating the EE by ``δR`` (axis in the base frame) makes ``R_c u`` point
    along ``r_d``.

    Args:
        R_c: (B, 3, 3) EE rotation (EE frame to base frame).
        u_ee: (B, 3) EE axis in the EE frame (normalised here).
        r_d: (B, 3) target axis in the base frame (normalised here).

    Returns:
        (B, 3) axis-angle rotation, radians, base frame.
    """
    current = safe_normalize((R_c @ u_ee.unsqueeze(-1)).squeeze(-1))
    target = safe_normalize(r_d)
    cross = torch.linalg.cross(current, target, dim=-1)
    sin = torch.linalg.vector_norm(cross, dim=-1, keepdim=True)
    cos = _dot(current, target)
    angle = torch.atan2(sin, cos)
    antiparallel = (sin <= EPS) & (cos < 0)
    axis = torch.where(antiparallel, any_perpendicular(current), safe_normalize(cross))
    return angle * axis


def _priority_sum(deltas: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    """``Σ_i (I − A_{<i}⁺ A_{<i}) δ_i`` over levels ``i`` of (B, L, 3) inputs."""
    total = torch.zeros_like(deltas[:, 0])
    for i in range(deltas.shape[1]):
        n = null_space_projector(axes[:, :i])
        total = total + (n @ deltas[:, i].unsqueeze(-1)).squeeze(-1)
    return total


def null_space_compose(
    translations: torch.Tensor,
    axes: torch.Tensor,
    rotations: torch.Tensor,
    rot_axes: Optional[torch.Tensor] = None,
    active: Optional[torch.Tensor] = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Combine prioritised controller outputs (level 0 = highest priority).

    Translation: ``δx = Σ_i (I − A_i⁺A_i) δx_i`` where ``A_i`` stacks the translation axes of
    the active levels ``< i``. Level 0 is therefore taken as is, and each lower level only
    acts in the null space of the axes already used. A position attractor contributes its
    axis (the error axis when it has no fixed axis), a force controller its ``u``; a level
    that produces no translation (rotation, gripper, "none") passes a zero translation and a
    zero axis and so neither moves nor constrains.

    Rotation: the same rule on the rotation chain, ``δR = Σ_i (I − B_i⁺B_i) δR_i`` with
    ``B_i`` stacking the rotation axes of the active levels ``< i``. For two rotation
    controllers this is ``δR = δR_1 + (I − a aᵀ) δR_2`` with ``a`` the first one's axis. By
    default a level's rotation axis is its normalised ``δR`` (so a rotation controller that
    is already aligned constrains nothing); ``rot_axes`` overrides it.

    Args:
        translations: (B, L, 3) per-level translations, metres, base frame.
        axes: (B, L, 3) per-level translation axes (zero rows = none), base frame.
        rotations: (B, L, 3) per-level axis-angle rotations, radians, base frame.
        rot_axes: (B, L, 3) per-level rotation axes, or None to use normalised ``rotations``.
        active: (B, L) bool mask of active levels, or None for all active. Inactive levels
            contribute neither motion nor axes.

    Returns:
        ``(δx, δR)``: (B, 3) translation in metres and (B, 3) axis-angle rotation in radians.
    """
    if rot_axes is None:
        rot_axes = safe_normalize(rotations)
    if active is not None:
        mask = active.to(translations.dtype).unsqueeze(-1)
        translations, axes = translations * mask, axes * mask
        rotations, rot_axes = rotations * mask, rot_axes * mask
    return _priority_sum(translations, axes), _priority_sum(rotations, rot_axes)
