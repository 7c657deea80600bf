"""ManiSkill's ``pd_ee_delta_pose`` arm controller with its base-frame EE pose cached.

On the CPU simulator (one scene per process) ManiSkill's ``PDEEPoseController.set_action``
spends most of a control step in small-tensor pose algebra: it computes ``ee_pose_at_base``
(the root link's pose inverted, times the EE link's pose) twice per action, the second time for
an IK argument the CPU solver ignores, and inverts the fixed root's pose each time. Measured on
this package's block task (`docs/experiments.md`, *Throughput*): ``set_action`` is ~65 % of a
bare control step's CPU time, the physics ~10 %, and one ``ee_pose_at_base`` 1.3 ms of the
controller's 3.6 ms.

:class:`CachedEEPoseController` returns the same numbers with less work: it keeps the root's
inverse while the root's pose is bit-for-bit unchanged, and the product while the EE's pose is
too, so the simulation is unchanged to the last bit (``tests/test_ee_pose_cache.py`` steps
both controllers side by side). :func:`cache_ee_pose_at_base` switches an agent's arm to it;
the tasks do that whenever they load their agent on the CPU simulator.
"""

from __future__ import annotations

from typing import Iterable

import torch
from mani_skill.agents.controllers.pd_ee_pose import PDEEPoseController
from mani_skill.utils.structs import Pose

__all__ = ["CachedEEPoseController", "cache_ee_pose_at_base", "uncache_ee_pose_at_base", "switch_class"]


class CachedEEPoseController(PDEEPoseController):
    """``PDEEPoseController`` whose ``ee_pose_at_base`` is recomputed only when the root's or the
    EE link's pose changed (compared exactly); every call returns its own ``Pose``, so a caller
    that edits one in place cannot corrupt the cache."""

    _base_cache: tuple | None = None  # (root raw pose, root inverse, EE raw pose, EE pose in the base frame)

    @property
    def ee_pose_at_base(self) -> Pose:
        root, ee = self.root_link.pose, self.ee_pose
        cache = self._base_cache
        if cache is not None and torch.equal(cache[0], root.raw_pose):
            if torch.equal(cache[2], ee.raw_pose):
                return Pose(raw_pose=cache[3].raw_pose.clone())
            to_base = cache[1]
        else:
            to_base = root.inv()
        at_base = to_base * ee
        self._base_cache = (root.raw_pose.clone(), to_base, ee.raw_pose.clone(), at_base)
        return Pose(raw_pose=at_base.raw_pose.clone())


def cache_ee_pose_at_base(agent) -> bool:
    """Switch ``agent``'s current ``pd_ee_pose``-family arm controllers to
    :class:`CachedEEPoseController` when its scene runs on the CPU; True if any was switched. On
    the GPU simulator the batched pose algebra is cheap beside the physics, and the controller's
    GPU path is left as ManiSkill wrote it."""
    if agent.scene.gpu_sim_enabled:
        return False
    return _switch(agent, PDEEPoseController, CachedEEPoseController)


def uncache_ee_pose_at_base(agent) -> bool:
    """Put ManiSkill's own ``PDEEPoseController`` back on ``agent``'s arm (benchmarks and tests
    compare the two); True if any controller was switched back."""
    return _switch(agent, CachedEEPoseController, PDEEPoseController)


def switch_class(objects: Iterable, old: type, new: type) -> bool:
    """Make every object of exactly type ``old`` an instance of ``new`` (a subclass or base of it
    with the same layout, so its state carries over); True if any was switched."""
    switched = False
    for obj in objects:
        if type(obj) is old:
            obj.__class__ = new
            switched = True
    return switched


def _switch(agent, old: type, new: type) -> bool:
    controller = agent.controller
    return switch_class(controller.controllers.values() if hasattr(controller, "controllers") else [controller], old, new)
