"""TAC-DoorOpen-v1: turn a latched lever handle, then pull the door open toward the robot.

**Randomisations** (per variation: handle family, length, thickness, height and position on
the door, panel width; per episode, below): the door's distance, lateral offset and yaw.

**Mechanism**: the panel turns on a vertical hinge (friction and damping set after build) and
opens toward the robot, so it must be pulled (the handle grasped or hooked). The lever turns on
a spindle along the door normal, positive when its tip goes down, with a return spring. A latch
holds the door shut until the handle passes ``LATCH_RELEASE`` (70°). It is a state per scene:
engaged at reset; freed while the handle is past release; once free it stays free while the door
is open by ``LATCH_ENGAGE`` or more, and engages again when the door comes back within it with
the handle below release (the bolt catches). While it is engaged the door's joint position and
velocity are reset to zero after every physics step, however far that step moved the door (a
grasping arm can pull it past ``LATCH_ENGAGE`` within one step), with batched
``set_qpos``/``set_qvel``, so it holds on the GPU backend too, unlike joint-limit changes.

**Success**: door angle φ > 0.436 rad (25°).

**Reward** (paper appendix A, signs made explicit):
``10·(d_{t-1} − d_t) + 10·(θ_t − θ_{t-1}) + 100·(φ_t − φ_{t-1}) + 100·succ − 0.1 − 0.01·hit``
with d the TCP–handle-middle distance (m), θ the handle angle and φ the door angle (rad). The
paper writes the force penalty as a constant 0.01; here it is paid on steps where the EE
contact force exceeds ``FORCE_PENALTY_THRESHOLD`` (hitting the door or frame).

``handle_reward_radius`` (m, default None: the paper's reward above): the handle term pays a
turn *down* only while the TCP is within this distance of the lever's middle, and charges every
turn back up wherever the hand is. Any arm link that sweeps over the lever turns it; with this
set, a turn made away from the hand earns nothing and its spring-back still costs, so holding
the lever down pays only when the hand is on it (a turn down and back nets at most zero).
"""

from __future__ import annotations

import numpy as np
import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation

from tac_maniskill.assets.door import HINGE_GAP, handle_pivot
from tac_maniskill.assets.variations import TASK_GROUPS
from tac_maniskill.envs.base import TACBaseEnv, pose_from_xyz_yaw
from tac_maniskill.envs.building import add_link_geometry

# randomised quantities (per episode), world frame
DOOR_X_RANGE = (0.15, 0.20)  #: x of the hinge line (panel centre plane), m
HANDLE_Y_RANGE = (-0.06, 0.06)  #: y of the lever's middle when shut, m
DOOR_YAW_RANGE = (-0.12, 0.12)  #: rad (±7°)

SUCCESS_ANGLE = 0.436  #: rad (25°)
LATCH_RELEASE = 1.22  #: handle angle that frees the latch, rad (70°)
LATCH_ENGAGE = 0.02  #: door angle below which the latch bolt catches, rad
_LATCH_RELEASE_F32, _LATCH_ENGAGE_F32 = np.float32(LATCH_RELEASE), np.float32(LATCH_ENGAGE)
HANDLE_LIMIT = 1.57  #: rad
DOOR_LIMIT = 1.57  #: rad
HINGE_FRICTION = 0.02  #: N·m
HINGE_DAMPING = 0.3  #: N·m·s/rad
HANDLE_SPRING = 0.5  #: return spring, N·m/rad
HANDLE_DAMPING = 0.02  #: N·m·s/rad
FORCE_PENALTY_THRESHOLD = 40.0  #: N
JOINT_DOWN = sapien.Pose(q=[0.7071068, 0.0, 0.7071068, 0.0])  # joint x axis -> -z: the door opens toward -x
JOINT_BACK = sapien.Pose(q=[0.0, 0.0, 0.0, 1.0])  # joint x axis -> -x: the lever tip turns down


@register_env("TAC-DoorOpen-v1", max_episode_steps=240)
class DoorOpenEnv(TACBaseEnv):
    TASK = "door_open"
    DEFAULT_GROUP = "simple"
    REWARD_TERMS = ("distance", "handle", "door", "success", "time", "force")
    MAX_DENSE_REWARD = 120.0
    CAMERA_EYE = (-0.02, -0.30, 0.55)
    CAMERA_TARGET = (0.09, 0.02, 0.32)
    HUMAN_CAMERA_EYE = (-0.45, -0.75, 0.75)
    HUMAN_CAMERA_TARGET = (0.1, 0.0, 0.3)

    def __init__(self, *args, handle_family: str = "simple", handle_reward_radius: float | None = None, **kwargs):
        """``handle_family``: the variation group, "simple" (cuboid and cylinder handles, the
        default), "complex" (cranked, curved, knob), "config_a", "config_b" or "varied" (every
        family but config_b, with drawn sections, bends, cranks, knobs, paddles and backings). None is refused:
        variations are drawn within one family, never across them (leave the argument out for
        the default). ``handle_reward_radius``: see the module docstring (m; None, the default,
        pays the paper's handle term)."""
        if handle_reward_radius is not None and not (
            isinstance(handle_reward_radius, (int, float)) and not isinstance(handle_reward_radius, bool)
            and 0.0 < float(handle_reward_radius) < float("inf")
        ):
            raise ValueError(f"handle_reward_radius={handle_reward_radius!r}: allowed None or a distance in metres > 0")
        self.handle_reward_radius = None if handle_reward_radius is None else float(handle_reward_radius)
        if handle_family is None:
            raise ValueError(
                f"handle_family=None is not a handle family; allowed {list(TASK_GROUPS['door_open'])} "
                f"(leave it out for the default {self.DEFAULT_GROUP!r}; variations are drawn within one family)"
            )
        super().__init__(*args, variation_group=handle_family, **kwargs)

    def _build_objects(self, geometries):
        arts = []
        for i, (spec, geom) in enumerate(zip(self.episode_specs, geometries)):
            builder = self.scene.create_articulation_builder()
            builder.set_scene_idxs([i])
            builder.initial_pose = sapien.Pose(p=[0.3, 0, 0])
            frame = builder.create_link_builder()
            frame.set_name("frame")
            add_link_geometry(frame, geom.links["frame"])
            door = builder.create_link_builder(frame)
            door.set_name("door")
            door.set_joint_name("hinge")
            door.set_joint_properties("revolute", limits=[(0.0, DOOR_LIMIT)], pose_in_parent=JOINT_DOWN, pose_in_child=JOINT_DOWN)
            add_link_geometry(door, geom.links["door"], density=300.0)
            handle = builder.create_link_builder(door)
            handle.set_name("handle")
            handle.set_joint_name("spindle")
            pivot = handle_pivot(spec)
            handle.set_joint_properties(
                "revolute",
                limits=[(0.0, HANDLE_LIMIT)],
                pose_in_parent=sapien.Pose(p=pivot, q=JOINT_BACK.q),
                pose_in_child=JOINT_BACK,
            )
            add_link_geometry(handle, geom.links["handle"], density=1000.0)
            arts.append(builder.build(name=f"door-{i}", fix_root_link=True))
        self.door = Articulation.merge(arts, name="door", merge_links=True)
        hinge, spindle = self.door.active_joints
        hinge.set_drive_properties(stiffness=0.0, damping=HINGE_DAMPING)
        hinge.set_friction(HINGE_FRICTION)
        spindle.set_drive_properties(stiffness=HANDLE_SPRING, damping=HANDLE_DAMPING)
        spindle.set_drive_target(torch.zeros(self.num_envs, device=self.device))
        spindle.set_friction(0.0)
        for obj in self.door.links_map["handle"]._objs:
            obj.disable_gravity = True  # the spring alone sets the handle's rest angle
        # lever middle in the door frame, to place the handle laterally
        self._lever_mid_y = torch.tensor(
            [-s.panel_width - HINGE_GAP + s.handle_edge_offset + s.handle_length / 2 for s in self.episode_specs], device=self.device
        )
        #: per scene: the latch's bolt is withdrawn (see the module docstring); engaged at build and reset
        self._latch_free = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        return {name: self.door.links_map[name] for name in ("frame", "door", "handle")}

    def _initialize_object(self, env_idx, options):
        b = len(env_idx)
        xyz = torch.zeros(b, 3)
        xyz[:, 0] = torch.empty(b).uniform_(*DOOR_X_RANGE)
        xyz[:, 1] = torch.empty(b).uniform_(*HANDLE_Y_RANGE) - self._lever_mid_y[env_idx]
        yaw = torch.empty(b).uniform_(*DOOR_YAW_RANGE)
        self.door.set_pose(pose_from_xyz_yaw(xyz, yaw))
        self.door.set_qpos(torch.zeros(b, 2))
        self.door.set_qvel(torch.zeros(b, 2))
        self._latch_free[env_idx] = False  # shut, handle at rest: the bolt is in

    # ------------------------------------------------------------------ latch
    def _after_simulation_step(self):
        super()._after_simulation_step()
        if not self.gpu_sim_enabled:
            self._hold_latch_cpu()
            return
        self.scene.px.gpu_fetch_articulation_qpos()
        self.scene.px.gpu_fetch_articulation_qvel()
        if self._hold_latch_batched():
            self.scene.px.gpu_apply_articulation_qpos()
            self.scene.px.gpu_apply_articulation_qvel()

    def _hold_latch_cpu(self):
        """The latch on the CPU sim (one scene): the same rule on SAPIEN's own arrays. It runs
        every physics substep, and there the batched tensor view costs more than the physics."""
        art = self.door._objs[0]
        qpos, qvel = art.qpos, art.qvel  # float32 arrays; the float32 constants compare as the tensors do
        free = bool(qpos[1] >= _LATCH_RELEASE_F32 or (self._latch_free[0] and qpos[0] >= _LATCH_ENGAGE_F32))
        self._latch_free[0] = free
        if not free and (qpos[0] != 0 or qvel[0] != 0):
            qpos[0], qvel[0] = 0.0, 0.0
            art.qpos, art.qvel = qpos, qvel

    def _hold_latch_batched(self) -> bool:
        """The latch on every scene at once; True if it held a door (set its joint state)."""
        qpos, qvel = self.door.get_qpos(), self.door.get_qvel()
        self._latch_free = (qpos[:, 1] >= LATCH_RELEASE) | (self._latch_free & (qpos[:, 0] >= LATCH_ENGAGE))
        hold = ~self._latch_free & ((qpos[:, 0] != 0) | (qvel[:, 0] != 0))
        if not hold.any():
            return False
        qpos, qvel = qpos.clone(), qvel.clone()
        qpos[hold, 0] = 0.0
        qvel[hold, 0] = 0.0
        self.door.set_qpos(qpos)
        self.door.set_qvel(qvel)
        return True

    # ------------------------------------------------------------------ measures and reward
    def door_angle(self) -> torch.Tensor:
        """φ (num_envs,), rad: 0 shut, positive open toward the robot."""
        return self.door.get_qpos()[:, 0]

    def handle_angle(self) -> torch.Tensor:
        """θ (num_envs,), rad: 0 at rest, positive with the lever tip down."""
        return self.door.get_qpos()[:, 1]

    def _measures(self):
        middle = self.semantic_keypoints()[:, self.keypoint_names.index("handle_middle")]
        return {
            "tcp_to_handle": torch.linalg.norm(self.agent.tcp.pose.p - middle, dim=1),
            "handle_angle": self.handle_angle(),
            "door_angle": self.door_angle(),
            "ee_force_norm": torch.linalg.norm(self.ee_contact_force(), dim=1),
        }

    def _success(self, m):
        return m["door_angle"] > SUCCESS_ANGLE

    def _reward_terms(self, prev, cur, success):
        turn = cur["handle_angle"] - prev["handle_angle"]
        if self.handle_reward_radius is not None:  # a turn down counts only with the hand on the lever
            turn = torch.where((turn > 0) & (cur["tcp_to_handle"] > self.handle_reward_radius), torch.zeros_like(turn), turn)
        return {
            "distance": 10.0 * (prev["tcp_to_handle"] - cur["tcp_to_handle"]),
            "handle": 10.0 * turn,
            "door": 100.0 * (cur["door_angle"] - prev["door_angle"]),
            "success": 100.0 * success.float(),
            "time": torch.full_like(cur["door_angle"], -0.1),
            "force": -0.01 * (cur["ee_force_norm"] > FORCE_PENALTY_THRESHOLD).float(),
        }

    def _task_obs(self, info):
        root = self.semantic_keypoints()[:, self.keypoint_names.index("handle_root")]
        return {"handle_root_pos": root, "door_angle": info["door_angle"][:, None], "handle_angle": info["handle_angle"][:, None]}
