"""ManiSkill's ``pd_ee_delta_pose`` arm controller that retries a step the CPU IK cannot solve.

On the CPU simulator ManiSkill 3.0.1's ``PDEEPoseController.set_action`` asks pinocchio's
iterative IK (100 iterations) for the joint positions of the commanded EE pose, and when it does
not converge keeps the arm where it is (its target becomes the start qpos). The same command
then fails again at the next step from the same state, so a policy whose observation does not
change either keeps sending it and holds still for the rest of the episode. Measured on the
frozen single-keypoint door policy (ground-truth ``handle_top``, config_a test doors 1 and 10,
`docs/experiments.md`, *Where the frozen door policy holds still*): the arm stopped 3.3 cm in
front of the lever with every joint more than 0.7 rad from its limits, the IK failing on a 3 cm
step with a 0.07 rad turn on 53 of 160 control steps, and the same command at 1/2, 1/4 and 1/10
of its size solved every one of them.

:class:`IKRetryEEPoseController` sends such a command at :data:`IK_RETRY_SCALES` of its size
(the first that solves) instead of holding still; a command the IK solves is sent as before, so
the simulation differs from ManiSkill's only where ManiSkill's arm would have held still. It is
opt-in (the tasks' ``ik_retry=True``): runs trained without it keep the dynamics they learned.
On the GPU simulator the IK is one batched least-squares step that always returns joint
positions, so there is nothing to retry and the tasks leave the controller as it is.
"""

from __future__ import annotations

import torch

from tac_maniskill.envs.ee_pose_cache import CachedEEPoseController, _switch

__all__ = ["IK_RETRY_SCALES", "IKRetryEEPoseController", "retry_failed_ik"]

#: fractions of a failed command tried in turn (the CPU IK fails on steps of ≳ 7 cm in free space
#: and on 3 cm ones near the arm's reach; halving twice covers both)
IK_RETRY_SCALES = (0.5, 0.25)


class IKRetryEEPoseController(CachedEEPoseController):
    """``pd_ee_delta_pose`` arm controller (with the cached base-frame EE pose) that, when the CPU
    IK finds no joint positions for the commanded delta, sends the same delta scaled by
    :data:`IK_RETRY_SCALES` in turn, the first the IK solves, and holds still only if none does.
    ``ik_failures`` counts the commands the IK could not solve at full size, ``ik_rescued`` those of
    them a smaller step carried (both since the controller was made or switched)."""

    ik_failures = 0
    ik_rescued = 0

    def set_action(self, action) -> None:
        super().set_action(action)
        if self.scene.gpu_sim_enabled or self._target_qpos is not self._start_qpos:
            return  # ManiSkill keeps the very start-qpos tensor as its target only when the IK failed
        self.ik_failures += 1
        action = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        for scale in IK_RETRY_SCALES:
            scaled = self._preprocess_action(action * scale)  # clipping and scaling are linear below the bounds
            target = self.compute_target_pose(self.ee_pose_at_base, scaled)
            qpos = self.kinematics.compute_ik(pose=target, q0=self.articulation.get_qpos(), current_pose=self.ee_pose_at_base,
                                              solver_config=self.config.delta_solver_config)
            if qpos is None:
                continue
            self.ik_rescued += 1
            self._target_pose, self._target_qpos = target, qpos
            if self.config.interpolate:
                self._step_size = (self._target_qpos - self._start_qpos) / self._sim_steps
            else:
                self.set_drive_targets(self._target_qpos)
            return


def retry_failed_ik(agent) -> bool:
    """Switch ``agent``'s cached ``pd_ee_pose`` arm controllers (:func:`~tac_maniskill.envs.ee_pose_cache.cache_ee_pose_at_base`)
    to :class:`IKRetryEEPoseController`; True if any was switched (never on the GPU simulator,
    whose IK does not fail)."""
    if agent.scene.gpu_sim_enabled:
        return False
    return _switch(agent, CachedEEPoseController, IKRetryEEPoseController)
