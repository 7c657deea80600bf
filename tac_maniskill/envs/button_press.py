"""TAC-ButtonPress-v1: press a spring-loaded button on top of a box with the closed gripper.

**Randomisations** (per variation: box size, button shape/size and position on the box top,
and in the ``varied`` group the travel, cap shape and return spring; per episode, below):
the box's xy position and yaw on the table.

**Success**: the button is pressed past ``PRESS_FRACTION`` of its travel.

**Reward** (paper appendix A, sign made explicit: moving closer is rewarded):
``10·(d_{t-1} − d_t) + 10·(j_t − j_{t-1}) + 100·succ − 0.1`` with d the TCP–button-centre
distance (m) and j the press depth as a fraction of the travel (0 at rest, 1 fully pressed).
"""

from __future__ import annotations

import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation

from tac_maniskill.assets.button import button_joint_origin
from tac_maniskill.envs.base import TACBaseEnv, pose_from_xyz_yaw
from tac_maniskill.envs.building import add_link_geometry

# randomised quantities (per episode), world frame
BOX_X_RANGE = (0.0, 0.08)  #: m
BOX_Y_RANGE = (-0.10, 0.10)  #: m
BOX_YAW_RANGE = (-0.26, 0.26)  #: rad (±15°)

PRESS_FRACTION = 0.6  #: success threshold on the press depth / travel
BUTTON_DAMPING = 5.0  #: N·s/m
JOINT_DOWN = sapien.Pose(q=[0.7071068, 0.0, 0.7071068, 0.0])  # joint x axis -> world -z


@register_env("TAC-ButtonPress-v1", max_episode_steps=120)
class ButtonPressEnv(TACBaseEnv):
    TASK = "button_press"
    REWARD_TERMS = ("distance", "press", "success", "time")
    CAMERA_EYE = (0.10, -0.30, 0.30)
    CAMERA_TARGET = (0.05, 0.0, 0.07)

    def _build_objects(self, geometries):
        arts = []
        for i, (spec, geom) in enumerate(zip(self.episode_specs, geometries)):
            builder = self.scene.create_articulation_builder()
            builder.set_scene_idxs([i])
            builder.initial_pose = sapien.Pose(p=[0.04, 0, 0])
            box = builder.create_link_builder()
            box.set_name("box")
            add_link_geometry(box, geom.links["box"])
            button = builder.create_link_builder(box)
            button.set_name("button")
            button.set_joint_name("button_joint")
            origin = button_joint_origin(spec)
            button.set_joint_properties(
                "prismatic",
                limits=[(0.0, spec.travel)],
                pose_in_parent=sapien.Pose(p=origin, q=JOINT_DOWN.q),
                pose_in_child=JOINT_DOWN,
            )
            add_link_geometry(button, geom.links["button"], density=200.0)
            arts.append(builder.build(name=f"button_box-{i}", fix_root_link=True))
        self.button_box = Articulation.merge(arts, name="button_box", merge_links=True)
        joint = self.button_box.active_joints[0]
        for obj, spec in zip(joint._objs, self.episode_specs):  # each button its own spring (ButtonSpec.spring_stiffness, N/m)
            obj.set_drive_properties(spec.spring_stiffness, BUTTON_DAMPING)
        joint.set_drive_target(torch.zeros(self.num_envs, device=self.device))
        joint.set_friction(0.0)
        for obj in self.button_box.links_map["button"]._objs:
            obj.disable_gravity = True  # the spring alone holds the cap up
        self.travel = torch.tensor([s.travel for s in self.episode_specs], device=self.device)
        return {"box": self.button_box.links_map["box"], "button": self.button_box.links_map["button"]}

    def _initialize_object(self, env_idx, options):
        b = len(env_idx)
        xyz = torch.zeros(b, 3)
        xyz[:, 0] = torch.empty(b).uniform_(*BOX_X_RANGE)
        xyz[:, 1] = torch.empty(b).uniform_(*BOX_Y_RANGE)
        yaw = torch.empty(b).uniform_(*BOX_YAW_RANGE)
        self.button_box.set_pose(pose_from_xyz_yaw(xyz, yaw))
        self.button_box.set_qpos(torch.zeros(b, 1))
        self.button_box.set_qvel(torch.zeros(b, 1))

    def press_fraction(self) -> torch.Tensor:
        """Press depth as a fraction of the travel (num_envs,)."""
        return self.button_box.get_qpos()[:, 0] / self.travel

    def _measures(self):
        centre = self.semantic_keypoints()[:, self.keypoint_names.index("button_center")]
        dist = torch.linalg.norm(self.agent.tcp.pose.p - centre, dim=1)
        return {"tcp_to_button": dist, "press_fraction": self.press_fraction()}

    def _success(self, m):
        return m["press_fraction"] >= PRESS_FRACTION

    def _reward_terms(self, prev, cur, success):
        return {
            "distance": 10.0 * (prev["tcp_to_button"] - cur["tcp_to_button"]),
            "press": 10.0 * (cur["press_fraction"] - prev["press_fraction"]),
            "success": 100.0 * success.float(),
            "time": torch.full_like(cur["tcp_to_button"], -0.1),
        }

    def _task_obs(self, info):
        return {
            "box_pos": self.button_box.links_map["box"].pose.p,
            "button_pos": self.semantic_keypoints()[:, self.keypoint_names.index("button_center")],
            "button_joint": info["press_fraction"][:, None],  # measured in evaluate() this step
        }
