"""Shared machinery of the three TAC tasks.

Every task: a Panda at the table's edge (base at x = -0.615 m, facing +x), one procedurally
generated object per parallel env built from a variation of the chosen split, the paper's
observation extras (EE pose, gripper width, EE contact force, then the task's own), and a
dense reward made of named terms computed from per-step measures (``_measures``): each term is
in ``info["reward_<term>"]`` and the dense reward is their sum.

Variations: ``split`` ("train" | "test"), ``variation`` (None: sample one from the split at
every reset, which rebuilds the scene; an int: always that index), ``variation_pool`` (with
``variation`` None: the indices a reset draws from, uniformly, instead of the whole split; an
index given k times is drawn k times as often, e.g. to oversample the hard part of the training
split), and for the door
``handle_family`` (a variation group, see ``tac_maniskill.assets.variations``). With a seed,
the same variation and initial state come back.

Ground-truth semantic keypoints and object axes (``semantic_keypoints()``,
``object_axes()``) are for evaluation and the TAC (Manual) baseline; they are not in the
policy's default observation.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
import sapien
import torch

from mani_skill.agents.robots import Panda
from mani_skill.envs.sapien_env import BaseEnv
import mani_skill.render.utils as render_utils
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs import Pose

from tac_maniskill import assets
from tac_maniskill.assets.shapes import ObjectGeometry
from tac_maniskill.assets.variations import SPLITS, load_variations
from tac_maniskill.envs.ee_pose_cache import cache_ee_pose_at_base
from tac_maniskill.envs.ik_retry import retry_failed_ik
from tac_maniskill.envs.link_pose_cache import cache_link_poses

#: The module gymnasium imports for an id ``"tac_maniskill:<id>"`` (``gym.make`` then finds the task).
ID_PREFIX = "tac_maniskill:"
#: EE links whose contact forces make up the "EE contact force" (the TCP has no collision shape).
EE_CONTACT_LINKS = ("panda_leftfinger", "panda_rightfinger", "panda_hand")
ROBOT_BASE_POSE = sapien.Pose(p=[-0.615, 0.0, 0.0])
#: The tasks' control mode when none is given (``control_mode`` absent or None).
DEFAULT_CONTROL_MODE = "pd_ee_delta_pose"
#: One render system per render device, held for the life of the process (:func:`keep_renderer`).
_KEPT_RENDER_SYSTEMS: dict[str, sapien.render.RenderSystem] = {}


def keep_renderer(device: sapien.Device) -> None:
    """Hold one render system on ``device`` for the rest of the process.

    SAPIEN tears its renderer down, compiled shader pipelines included, when the last render
    system goes. Each env made after the previous one was closed then paid the first frame's
    pipeline compilation again: 6–12 s on lavapipe, against 0.1 s for any later frame (measured
    on a held-out evaluation that makes one env per episode). A render system kept here keeps
    the renderer, so only a process's first frame pays."""
    key = str(device)
    if key not in _KEPT_RENDER_SYSTEMS:
        _KEPT_RENDER_SYSTEMS[key] = sapien.render.RenderSystem(device)


class TACBaseEnv(BaseEnv):
    SUPPORTED_ROBOTS = ["panda"]
    agent: Panda

    TASK: ClassVar[str] = ""  #: key of the variation file
    DEFAULT_GROUP: ClassVar[str] = "default"
    REWARD_TERMS: ClassVar[tuple[str, ...]] = ()
    MAX_DENSE_REWARD: ClassVar[float] = 110.0  #: per-step bound used for normalized_dense
    CAMERA_EYE: ClassVar[tuple[float, float, float]] = (-0.3, 0.0, 0.6)
    CAMERA_TARGET: ClassVar[tuple[float, float, float]] = (0.1, 0.0, 0.1)
    CAMERA_FOV: ClassVar[float] = 1.0  #: rad, vertical
    #: Panda arm joint positions at reset (7, rad) when a task needs other than the table scene's
    #: rest pose; the same ``robot_init_qpos_noise`` is added.
    ROBOT_REST_QPOS: ClassVar[tuple[float, ...] | None] = None
    HUMAN_CAMERA_EYE: ClassVar[tuple[float, float, float]] = (-0.2, -0.7, 0.7)
    HUMAN_CAMERA_TARGET: ClassVar[tuple[float, float, float]] = (0.05, 0.0, 0.2)

    def __init__(
        self,
        *args,
        robot_uids: str = "panda",
        split: str = "train",
        variation: int | None = None,
        variation_group: str | None = None,
        variation_pool: tuple[int, ...] | list[int] | None = None,
        robot_init_qpos_noise: float = 0.02,
        ik_retry: bool = False,
        **kwargs,
    ):
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; allowed {list(SPLITS)}")
        self.split = split
        self.variation_group = variation_group or self.DEFAULT_GROUP
        self.specs = load_variations(self.TASK, split, self.variation_group)
        if variation is not None:
            if isinstance(variation, bool) or not isinstance(variation, (int, np.integer)) or not 0 <= variation < len(self.specs):
                raise ValueError(
                    f"variation={variation!r} is not valid for the {split} split of {self.TASK}/{self.variation_group}: "
                    f"allowed None or an int in [0, {len(self.specs) - 1}]"
                )
            variation = int(variation)
        self.fixed_variation = variation
        self.variation_pool = self._check_variation_pool(variation_pool, variation, split)
        self.robot_init_qpos_noise = robot_init_qpos_noise
        if not isinstance(ik_retry, bool):
            raise ValueError(f"ik_retry={ik_retry!r}: allowed True or False")
        self.ik_retry = ik_retry
        if kwargs.get("control_mode") is None:  # absent or None (what ManiSkill's scripts pass without the flag)
            kwargs["control_mode"] = DEFAULT_CONTROL_MODE
        if variation is None:
            kwargs.setdefault("reconfiguration_freq", 1)  # a new object at every reset
        self._prev_measures: dict[str, torch.Tensor] | None = None
        self._last_measures: dict[str, torch.Tensor] | None = None
        super().__init__(*args, robot_uids=robot_uids, **kwargs)
        if render_utils.can_render(self._render_device):
            keep_renderer(self._render_device)

    def _check_variation_pool(self, pool, variation, split: str) -> np.ndarray | None:
        if pool is None:
            return None
        if variation is not None:
            raise ValueError(f"variation={variation!r} and variation_pool={pool!r}: give one (a fixed index or the indices to draw from)")
        idx = np.asarray(list(pool))
        n = len(self.specs)
        if idx.size == 0 or idx.dtype.kind not in "iu" or idx.min() < 0 or idx.max() >= n:
            raise ValueError(f"variation_pool={pool!r} for the {split} split of {self.TASK}/{self.variation_group}: "
                             f"allowed a non-empty list of ints in [0, {n - 1}]")
        return idx.astype(np.int64)

    # ------------------------------------------------------------------ gymnasium spec
    # ``gym.make`` gives the env a spec whose id is the registered one, without the module part
    # even when made as "tac_maniskill:<id>". Tools that re-make an env from a recorded spec in
    # another process (ManiSkill's RecordEpisode stores ``spec.id``; its replay_trajectory calls
    # gym.make on it) would then find no such id, as nothing has imported this package there. The
    # spec this env keeps carries the prefix, so that id makes the env in a fresh process.
    @property
    def spec(self):
        return self.__dict__.get("_tac_spec")

    @spec.setter
    def spec(self, spec) -> None:
        if spec is not None and isinstance(spec.id, str) and not spec.id.startswith(ID_PREFIX):
            spec = dataclasses.replace(spec, id=ID_PREFIX + spec.id)
        self.__dict__["_tac_spec"] = spec

    # ------------------------------------------------------------------ cameras
    @property
    def _default_sensor_configs(self):
        pose = sapien_utils.look_at(eye=self.CAMERA_EYE, target=self.CAMERA_TARGET)
        return [CameraConfig("base_camera", pose, 128, 128, self.CAMERA_FOV, 0.01, 100)]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=self.HUMAN_CAMERA_EYE, target=self.HUMAN_CAMERA_TARGET)
        return CameraConfig("render_camera", pose, 512, 512, 1.0, 0.01, 100)

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        super()._load_agent(options, ROBOT_BASE_POSE)
        cache_ee_pose_at_base(self.agent)  # the same simulation, ~half the arm controller's CPU time
        if self.ik_retry:  # a step the CPU IK cannot solve is sent smaller instead of holding the arm still
            retry_failed_ik(self.agent)
        cache_link_poses(self, (self.agent.tcp, self.agent.robot.root))  # one read of each per physics state

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()
        if self.fixed_variation is not None:
            idx = np.full(self.num_envs, self.fixed_variation)
        elif self.variation_pool is not None:
            idx = self.variation_pool[np.asarray(self._batched_episode_rng.randint(0, len(self.variation_pool)))]
        else:
            idx = np.asarray(self._batched_episode_rng.randint(0, len(self.specs)))
        self.variation_idx = torch.as_tensor(idx, device=self.device)
        self.episode_specs = [self.specs[i] for i in idx]
        geometries = [assets.generate(spec) for spec in self.episode_specs]
        self._object_links = self._build_objects(geometries)
        self._setup_keypoints(geometries)

    def _build_objects(self, geometries: list[ObjectGeometry]) -> dict[str, Any]:
        """Build one object per parallel env (per-env builders, then merge); return the
        merged ManiSkill links/actors by geometry link name."""
        raise NotImplementedError

    def _setup_keypoints(self, geometries: list[ObjectGeometry]) -> None:
        self.keypoint_names = list(geometries[0].keypoints)
        self._axes_link = geometries[0].axes_link
        groups: dict[str, list[int]] = {}
        for k, name in enumerate(self.keypoint_names):
            groups.setdefault(geometries[0].keypoints[name][0], []).append(k)
        self._keypoint_groups = {}
        for link, ks in groups.items():
            local = np.stack([[g.keypoints[self.keypoint_names[k]][1] for k in ks] for g in geometries])
            self._keypoint_groups[link] = (ks, torch.as_tensor(local, dtype=torch.float32, device=self.device))

    # ------------------------------------------------------------------ state-derived caches
    # Reads of the simulator that several callers need in the same state (the env's own
    # observation, the TAC wrapper's controllers and keypoints) are computed once per physics
    # state: ``_state_version`` changes after every physics step, episode initialisation and
    # state set, and a cached value is reused only while it matches. On CPU, ManiSkill builds
    # the EE contact force from the contact list in Python, which costs as much as a fifth of a
    # control step.
    _state_version = 0
    #: (num_envs,) bool, envs initialised since the last physics step (None: none of them)
    _contacts_stale: torch.Tensor | None = None

    def _state_changed(self) -> None:
        self._state_version += 1

    def _cached(self, key: str, compute):
        cache = self.__dict__.setdefault("_state_cache", {})
        hit = cache.get(key)
        if hit is not None and hit[0] == self._state_version:
            return hit[1]
        value = compute()
        cache[key] = (self._state_version, value)
        return value

    def _after_simulation_step(self):
        self._contacts_stale = None
        self._state_changed()

    def set_state_dict(self, state: dict, env_idx: torch.Tensor = None):
        super().set_state_dict(state, env_idx)
        self._state_changed()

    def _link_matrix(self, link: str) -> torch.Tensor:
        """(num_envs, 4, 4) world pose of an object link, cached per physics state."""
        return self._cached(f"pose:{link}", lambda: self._object_links[link].pose.to_transformation_matrix())

    # ------------------------------------------------------------------ ground truth
    def semantic_keypoints(self) -> torch.Tensor:
        """World-frame semantic keypoints (num_envs, K, 3), m, in ``keypoint_names`` order."""
        out = torch.empty(self.num_envs, len(self.keypoint_names), 3, device=self.device)
        for link, (ks, local) in self._keypoint_groups.items():
            mat = self._link_matrix(link)
            out[:, ks] = local @ mat[:, :3, :3].transpose(1, 2) + mat[:, None, :3, 3]
        return out

    def object_axes(self) -> torch.Tensor:
        """Object axes (num_envs, 3, 3): column i is the object's i-th axis in the world frame."""
        return self._link_matrix(self._axes_link)[:, :3, :3].clone()

    def object_pose_matrix(self) -> torch.Tensor:
        """(num_envs, 4, 4) world pose of the object's frame (the link the object axes are of:
        the block, the button's box, the door's handle), from the simulator state."""
        return self._link_matrix(self._axes_link).clone()

    # ------------------------------------------------------------------ episode
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self._state_changed()  # the robot and objects move below: nothing read before is current
        with torch.device(self.device):
            self.table_scene.initialize(env_idx)
            if self.ROBOT_REST_QPOS is not None:
                qpos = self.agent.robot.get_qpos()[env_idx].clone()
                arm = torch.tensor(self.ROBOT_REST_QPOS, dtype=qpos.dtype)
                qpos[:, :7] = arm + torch.randn(len(env_idx), 7) * self.robot_init_qpos_noise
                self.agent.reset(qpos)
            self._initialize_object(env_idx, options)
        self._prev_measures = None
        # the simulator's contact list is the last physics step's: for an env just initialised
        # it still holds the previous episode's final contacts, so its EE force reads as zero
        # until it has been stepped
        if self._contacts_stale is None:
            self._contacts_stale = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        self._contacts_stale[env_idx] = True
        self._state_changed()

    def _initialize_object(self, env_idx: torch.Tensor, options: dict) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ measures, evaluate, reward
    def ee_contact_force(self) -> torch.Tensor:
        """Net contact force on the fingers and hand (num_envs, 3), N, world frame: the force the
        environment applies to the EE; zero for an env not stepped since its episode began (the
        contact list would still be the previous episode's). Cached per physics state (do not
        modify the result)."""

        def compute():
            force = self.agent.robot.get_net_contact_forces(list(EE_CONTACT_LINKS)).sum(dim=1)
            stale = self._contacts_stale
            return force if stale is None else torch.where(stale[:, None], torch.zeros_like(force), force)

        return self._cached("ee_force", compute)

    def _measures(self) -> dict[str, torch.Tensor]:
        """Per-env scalars the reward and success are computed from (each (num_envs,))."""
        raise NotImplementedError

    def _success(self, m: dict[str, torch.Tensor]) -> torch.Tensor:
        raise NotImplementedError

    def _reward_terms(self, prev: dict, cur: dict, success: torch.Tensor) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def evaluate(self) -> dict:
        cur = self._measures()
        prev = self._prev_measures if self._prev_measures is not None else cur
        self._last_measures = cur
        success = self._success(cur)
        terms = self._reward_terms(prev, cur, success)
        info = {"success": success, "variation": self.variation_idx.clone()}
        info.update(cur)
        info.update({f"reward_{k}": v for k, v in terms.items()})
        return info

    def _before_control_step(self):
        self._prev_measures = self._last_measures

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return sum(info[f"reward_{k}"] for k in self.REWARD_TERMS)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / self.MAX_DENSE_REWARD

    # ------------------------------------------------------------------ observations
    def _get_obs_extra(self, info: dict):
        qpos = self.agent.robot.get_qpos()
        obs = dict(
            tcp_pose=self.agent.tcp.pose.raw_pose,
            gripper_width=qpos[:, -2:].sum(dim=1, keepdim=True),
            ee_force=self.ee_contact_force(),
        )
        obs.update(self._task_obs(info))
        return obs

    def _task_obs(self, info: dict) -> dict[str, torch.Tensor]:
        raise NotImplementedError


def pose_from_xyz_yaw(xyz: torch.Tensor, yaw: torch.Tensor) -> Pose:
    """Batched pose from positions (B, 3) m and yaw angles about world z (B,) rad."""
    q = torch.zeros(len(yaw), 4, device=yaw.device)
    q[:, 0] = torch.cos(yaw / 2)
    q[:, 3] = torch.sin(yaw / 2)
    return Pose.create_from_pq(p=xyz, q=q)
