"""The robot's TCP and root link poses, read from the CPU simulator once per physics state.

On the CPU simulator a ``Link.pose`` read builds a batched ``Pose`` from SAPIEN's entity pose
(~0.1 ms here), and one TAC policy step (two control steps) reads the TCP's pose ~11 times (the
arm controller's ``ee_pose_at_base`` four times, the env's evaluation and observation twice
each, the TAC wrapper three times) and the fixed root's four times, all but two of them in a
physics state already read. :func:`cache_link_poses` switches those links to
:class:`StateCachedPoseLink`, which reuses the last read while the env's physics-state version
(:meth:`TACBaseEnv._state_changed`: after every physics step, episode initialisation and state
set) has not changed; every read returns its own ``Pose``, so a caller that edits one in place
cannot corrupt the cache, and the values are the simulator's, bit for bit
(``tests/test_link_pose_cache.py`` steps cached and uncached envs side by side).
"""

from __future__ import annotations

import weakref
from typing import Callable, Iterable

from mani_skill.utils.structs import Link, Pose

from tac_maniskill.envs.ee_pose_cache import switch_class

__all__ = ["StateCachedPoseLink", "cache_link_poses", "uncache_link_poses"]


class StateCachedPoseLink(Link):
    """A ``Link`` whose ``pose`` is read once per physics state (see the module docstring)."""

    _state_version_of: Callable[[], int] | None = None
    _pose_cache: tuple | None = None  # (state version, raw pose)

    @property
    def pose(self) -> Pose:
        version = self._state_version_of() if self._state_version_of is not None else None
        cache = self._pose_cache
        if version is not None and cache is not None and cache[0] == version:
            return Pose(raw_pose=cache[1].clone())
        pose = Link.pose.fget(self)
        self._pose_cache = (version, pose.raw_pose.clone())
        return pose

    @pose.setter
    def pose(self, arg) -> None:
        self._pose_cache = None
        Link.pose.fset(self, arg)


def cache_link_poses(env, links: Iterable[Link]) -> bool:
    """Switch ``links`` of ``env`` (a task env with ``_state_version``) to
    :class:`StateCachedPoseLink` when it runs on the CPU simulator; True if any was switched. The
    GPU simulator reads poses from a batched buffer, which is cheap, and is left as it is."""
    if env.gpu_sim_enabled:
        return False
    links = tuple(links)
    switched = switch_class(links, Link, StateCachedPoseLink)
    ref = weakref.ref(env)
    for link in links:
        if isinstance(link, StateCachedPoseLink):
            link._state_version_of = lambda ref=ref: getattr(ref(), "_state_version", None)  # None: the env is gone, no caching
            link._pose_cache = None
    return switched


def uncache_link_poses(links: Iterable[Link]) -> bool:
    """Put ManiSkill's ``Link`` back (benchmarks and tests compare the two); True if any was."""
    return switch_class(links, StateCachedPoseLink, Link)
