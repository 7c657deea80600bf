"""Object-centric task-axes controllers (paper section IV) and their conversion to
ManiSkill ``pd_ee_delta_pose`` actions.

``math``: the laws as pure batched functions; ``specs``: controllers and sets as data;
``sets``: the paper's sets; ``laws``: one class per law, picked through a table; ``plan``: what
the laws read and their composition over priority levels; ``choice``: the policy's discrete
action over a set; ``frames``: the robot base frame; ``action``: ``pd_ee_delta_pose`` actions.
"""

from tac_maniskill.controllers.action import (
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    MANISKILL_ROTATION_SIGN,
    EEActionConfig,
    ee_delta_to_action,
)
from tac_maniskill.controllers.choice import ControllerChoice
from tac_maniskill.controllers.frames import RobotFrame, tcp_pose_in_base
from tac_maniskill.controllers.laws import LAWS, Law, law_for
from tac_maniskill.controllers.plan import ControllerPlan, EEState, Targets, candidate_axes
from tac_maniskill.controllers.sets import (
    SET_KINDS,
    TASKS,
    controller_set,
    keypoints_axes_set,
    keypoints_set,
    manual_set,
    named_controllers,
    resolve_controllers,
)
from tac_maniskill.controllers.specs import (
    Axis,
    ControllerSet,
    ControllerSpec,
    Gains,
    Kind,
)
from tac_maniskill.controllers.math import (
    any_perpendicular,
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    curl_attractor,
    euler_angles_to_matrix,
    force_admittance,
    force_attractor,
    matrix_to_axis_angle,
    matrix_to_euler_angles,
    matrix_to_quaternion,
    null_space_compose,
    null_space_projector,
    position_attractor,
    projection,
    quaternion_multiply,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
    rotation_alignment,
    safe_normalize,
)

__all__ = [
    "SET_KINDS",
    "TASKS",
    "controller_set",
    "keypoints_axes_set",
    "keypoints_set",
    "manual_set",
    "named_controllers",
    "resolve_controllers",
    "ControllerChoice",
    "RobotFrame",
    "LAWS",
    "Law",
    "law_for",
    "Axis",
    "ControllerPlan",
    "ControllerSet",
    "ControllerSpec",
    "EEState",
    "Gains",
    "Kind",
    "Targets",
    "candidate_axes",
    "GRIPPER_CLOSED",
    "GRIPPER_OPEN",
    "MANISKILL_ROTATION_SIGN",
    "EEActionConfig",
    "ee_delta_to_action",
    "tcp_pose_in_base",
    "any_perpendicular",
    "axis_angle_to_matrix",
    "axis_angle_to_quaternion",
    "curl_attractor",
    "euler_angles_to_matrix",
    "force_admittance",
    "force_attractor",
    "matrix_to_axis_angle",
    "matrix_to_euler_angles",
    "matrix_to_quaternion",
    "null_space_compose",
    "null_space_projector",
    "position_attractor",
    "projection",
    "quaternion_multiply",
    "quaternion_to_axis_angle",
    "quaternion_to_matrix",
    "rotation_alignment",
    "safe_normalize",
]
