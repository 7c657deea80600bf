"""Deprecated location of :mod:`tac_maniskill.keypoints.provider`, kept for one release."""

from tac_maniskill.keypoints.provider import (  # noqa: F401
    REFRESH_MODES,
    PROVIDER_NAMES,
    KeypointProvider,
    GroundTruthKeypoints,
    resolve_provider,
    provider_refresh,
    provider_object_axes,
    coarsest_refresh,
)

__all__ = ["REFRESH_MODES", "PROVIDER_NAMES", "KeypointProvider", "GroundTruthKeypoints", "resolve_provider", "provider_refresh", "provider_object_axes", "coarsest_refresh"]
