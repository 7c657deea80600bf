"""TAC-BlockTumble-v1: tumble a block 90° away from the robot with the closed gripper.

**Randomisations** (per variation: the block's three side lengths, 0.07–0.16 m; per episode,
below): the block's xy position and yaw. The tumble axis of an episode is the block's own y
axis at reset (horizontal, across the push direction), so the yaw picks it.

**Target orientation**: the block turned +90° about that axis, i.e. the face that looked at
the robot (local −x) now faces up. θ is the angle (rad) between that face's normal and world
+z; **success** when θ < ``SUCCESS_ANGLE`` (15°), whatever the block's yaw about z.

**Reward** (paper appendix A, signs made explicit):
``10·(d_{t-1} − d_t) + 10·(θ_{t-1} − θ_t) + 100·succ − 0.1`` with d the TCP–block-centre
distance (m).
"""

from __future__ import annotations

import numpy as np
import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Actor

from tac_maniskill.assets.specs import BlockSpec
from tac_maniskill.envs.base import TACBaseEnv, pose_from_xyz_yaw
from tac_maniskill.envs.building import add_link_geometry

# randomised quantities (per episode), world frame
BLOCK_NEAR_FACE_X_RANGE = (-0.03, 0.03)  #: x of the block face nearest the robot, m (within the arm's low reach)
BLOCK_Y_RANGE = (-0.08, 0.08)  #: m
BLOCK_YAW_RANGE = (-0.35, 0.35)  #: rad (±20°)

SUCCESS_ANGLE = float(np.deg2rad(15.0))  #: rad


@register_env("TAC-BlockTumble-v1", max_episode_steps=120)
class BlockTumbleEnv(TACBaseEnv):
    TASK = "block_tumble"
    REWARD_TERMS = ("distance", "orientation", "success", "time")
    # arm drawn back so the hand starts behind and above every block (TCP near x = -0.10, z = 0.24)
    ROBOT_REST_QPOS = (0.0, 0.0, 0.0, -2.3, 0.0, 2.3, float(np.pi / 4))
    CAMERA_EYE = (0.12, -0.38, 0.34)
    CAMERA_TARGET = (0.09, 0.0, 0.07)

    def _build_objects(self, geometries):
        material = sapien.physx.PhysxMaterial(BlockSpec.STATIC_FRICTION, BlockSpec.DYNAMIC_FRICTION, 0.0)
        actors = []
        for i, (spec, geom) in enumerate(zip(self.episode_specs, geometries)):
            builder = self.scene.create_actor_builder()
            builder.set_scene_idxs([i])
            builder.initial_pose = sapien.Pose(p=[0.2, 0, spec.size[2] / 2])
            density = BlockSpec.MASS / spec.volume()  # chamfered blocks weigh the same
            add_link_geometry(builder, geom.links["block"], material=material, density=density)
            actors.append(builder.build(name=f"block-{i}"))
        self.block = Actor.merge(actors, name="block")
        self.block_size = torch.tensor([s.size for s in self.episode_specs], dtype=torch.float32, device=self.device)
        return {"block": self.block}

    def _initialize_object(self, env_idx, options):
        b = len(env_idx)
        xyz = torch.zeros(b, 3)
        xyz[:, 0] = torch.empty(b).uniform_(*BLOCK_NEAR_FACE_X_RANGE) + self.block_size[env_idx, 0] / 2
        xyz[:, 1] = torch.empty(b).uniform_(*BLOCK_Y_RANGE)
        xyz[:, 2] = self.block_size[env_idx, 2] / 2
        yaw = torch.empty(b).uniform_(*BLOCK_YAW_RANGE)
        self.block.set_pose(pose_from_xyz_yaw(xyz, yaw))
        self.block.set_linear_velocity(torch.zeros(b, 3))
        self.block.set_angular_velocity(torch.zeros(b, 3))

    def tumble_angle(self) -> torch.Tensor:
        """θ (num_envs,), rad: angle between the block's local −x face normal and world +z."""
        rot = self.block.pose.to_transformation_matrix()[:, :3, :3]
        up = -rot[:, 2, 0]  # z component of the world-frame −x axis
        return torch.arccos(up.clamp(-1.0, 1.0))

    def _measures(self):
        dist = torch.linalg.norm(self.agent.tcp.pose.p - self.block.pose.p, dim=1)
        return {"tcp_to_block": dist, "tumble_angle": self.tumble_angle()}

    def _success(self, m):
        return m["tumble_angle"] < SUCCESS_ANGLE

    def _reward_terms(self, prev, cur, success):
        return {
            "distance": 10.0 * (prev["tcp_to_block"] - cur["tcp_to_block"]),
            "orientation": 10.0 * (prev["tumble_angle"] - cur["tumble_angle"]),
            "success": 100.0 * success.float(),
            "time": torch.full_like(cur["tcp_to_block"], -0.1),
        }

    def _task_obs(self, info):
        return {"block_pose": self.block.pose.raw_pose, "block_size": self.block_size}
