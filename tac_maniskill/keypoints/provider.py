"""Where the controllers' keypoint targets and candidate object axes come from.

A *keypoint provider* is any callable ``provider(env, obs) -> (num_envs, K, 3)`` returning K
world-frame points (metres) per parallel env, in a fixed order that the controller sets index
(``kp0 … kp{K-1}``). ``env`` is the unwrapped ManiSkill env, ``obs`` the latest raw observation
the env returned (for a provider that reads a camera image; a provider may also render the
env's sensors itself). Two optional attributes refine how the wrapper uses it:

* ``refresh``: the finest schedule at which calling it is cheap, one of :data:`REFRESH_MODES`
  (a plain callable counts as ``"reset"``: it is called at reset only);
* ``object_axes(env, obs) -> (num_envs, 3, 3)``: the candidate object axes (columns, world
  frame). Without it the env's ground-truth ``object_axes()`` are used, which is what the paper
  does ("we directly use the object axes and the global axes as our candidate axes").

:class:`GroundTruthKeypoints` reads the env's semantic keypoints (``semantic_keypoints()``):
it is for evaluation, the scripted solvers and the TAC (Manual) baseline. A descriptor-based
provider (Dense Object Nets) plugs in as another callable with the same signature.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence, Union, runtime_checkable

import torch

__all__ = [
    "REFRESH_MODES",
    "KeypointNotFoundError",
    "PROVIDER_NAMES",
    "KeypointProvider",
    "GroundTruthKeypoints",
    "resolve_provider",
    "provider_refresh",
    "provider_object_axes",
    "coarsest_refresh",
]

REFRESH_MODES = ("reset", "policy_step", "control_step")
PROVIDER_NAMES = ("ground_truth", "descriptor", "ground_truth:<name>[,<name>...]", "jittered:<name>")
"""Keypoint providers by name (``TACWrapper(keypoints=...)``)."""
"""Keypoint refresh schedules, coarsest first: once per episode (at reset), after every policy
step, after every control step."""


class KeypointNotFoundError(RuntimeError):
    """A provider found no trustworthy keypoint in an image (e.g. no pixels of the keypoint's
    part with valid depth: the part is hidden or out of view). ``TACWrapper`` redraws a reset
    that raises it (``keypoint_redraws``)."""


@runtime_checkable
class KeypointProvider(Protocol):
    """``provider(env, obs)`` -> (num_envs, K, 3) world-frame keypoints, metres."""

    def __call__(self, env: Any, obs: Any) -> torch.Tensor: ...


class GroundTruthKeypoints:
    """The env's semantic keypoints and object axes, read from the simulator state.

    Cheap (a few link poses), so it may be refreshed every control step; it tracks moving parts
    such as the door handle exactly. The names are the env's ``keypoint_names``, or the subset
    ``select`` in that order (e.g. ``("handle_top",)`` for a single-keypoint policy).
    """

    refresh = "control_step"

    def __init__(self, select: Sequence[str] | None = None):
        self.select = tuple(select) if select else None
        self._index: tuple[tuple[str, ...], list[int]] | None = None

    def _indices(self, env: Any) -> list[int] | None:
        if self.select is None:
            return None
        names = tuple(env.keypoint_names)
        if self._index is None or self._index[0] != names:
            unknown = [n for n in self.select if n not in names]
            if unknown:
                raise ValueError(f"unknown keypoint name(s) {unknown}; this env has {list(names)}")
            self._index = (names, [names.index(n) for n in self.select])
        return self._index[1]

    def __call__(self, env: Any, obs: Any = None) -> torch.Tensor:
        kp = env.semantic_keypoints()
        idx = self._indices(env)
        return kp if idx is None else kp[:, idx]

    def object_axes(self, env: Any, obs: Any = None) -> torch.Tensor:
        return env.object_axes()

    def names(self, env: Any) -> list[str]:
        """Keypoint names in index order (``kp0`` is the first)."""
        return list(self.select) if self.select is not None else list(env.keypoint_names)

    def __repr__(self) -> str:
        return f"GroundTruthKeypoints({list(self.select)!r})" if self.select else "GroundTruthKeypoints()"


ProviderLike = Union[str, Callable[[Any, Any], torch.Tensor]]


def resolve_provider(provider: ProviderLike) -> Callable[[Any, Any], torch.Tensor]:
    """``"ground_truth"`` -> :class:`GroundTruthKeypoints`; ``"ground_truth:a,b"`` -> the same,
    restricted to the named semantic points in that order; ``"jittered:handle_top"`` -> a
    :class:`~tac_maniskill.keypoints.jitter.JitteredHandleKeypoint` (the door's point moved along
    the lever once per episode); ``"descriptor"`` -> a
    :class:`~tac_maniskill.keypoints.DescriptorKeypoints` with the family's shipped checkpoint and
    reference (family from the env at the first call); a callable is returned unchanged."""
    if isinstance(provider, str):
        if provider == "ground_truth":
            return GroundTruthKeypoints()
        if provider.startswith("ground_truth:"):
            names = [n for n in provider.split(":", 1)[1].split(",") if n]
            if not names:
                raise ValueError(f"keypoint provider {provider!r}: name at least one semantic point after 'ground_truth:'")
            return GroundTruthKeypoints(names)
        if provider.startswith("jittered:"):
            from tac_maniskill.keypoints.jitter import JitteredHandleKeypoint

            return JitteredHandleKeypoint(provider.split(":", 1)[1])
        if provider == "descriptor":
            from tac_maniskill.keypoints.descriptor_provider import DescriptorKeypoints

            return DescriptorKeypoints()
        raise ValueError(f"unknown keypoint provider {provider!r}: allowed {list(PROVIDER_NAMES)} or a callable (env, obs) -> (num_envs, K, 3)")
    if not callable(provider):
        raise ValueError(f"keypoints={provider!r} is neither 'ground_truth' nor a callable (env, obs) -> (num_envs, K, 3)")
    return provider


def provider_refresh(provider: Callable) -> str:
    """The finest refresh schedule ``provider`` declares (``"reset"`` when it declares none)."""
    mode = getattr(provider, "refresh", "reset")
    if mode not in REFRESH_MODES:
        raise ValueError(f"{provider!r}.refresh = {mode!r}; allowed {list(REFRESH_MODES)}")
    return mode


def provider_object_axes(provider: Callable, env: Any, obs: Any) -> torch.Tensor:
    """Candidate object axes (num_envs, 3, 3), columns in the world frame: the provider's own
    ``object_axes`` when it has one, else the env's ground truth."""
    fn = getattr(provider, "object_axes", None)
    return fn(env, obs) if fn is not None else env.object_axes()


def coarsest_refresh(*modes: str) -> str:
    """The coarsest of the given refresh schedules (``"reset"`` < ``"policy_step"`` < ...)."""
    for mode in modes:
        if mode not in REFRESH_MODES:
            raise ValueError(f"unknown refresh schedule {mode!r}; allowed {list(REFRESH_MODES)}")
    return min(modes, key=REFRESH_MODES.index)
