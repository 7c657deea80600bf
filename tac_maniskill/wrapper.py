"""TACWrapper: a discrete policy action picks task-axes controllers that drive ``pd_ee_delta_pose``.

    env = gym.make("TAC-DoorOpen-v1", obs_mode="state")
    env = TACWrapper(env, controllers="keypoints+axes", priority_levels=2)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step([0, 51])   # gripper(open), level 2 empty

**Action.** With one priority level the action space is ``Discrete(N)``, N the set size. With
L levels it is ``MultiDiscrete([N, N+1, …, N+1])``: level 0 (highest priority) picks one of
the N controllers, each lower level one of them or N = "none". (The top level has no "none",
so that every element of the space is a valid action; an idle top level would leave the
lower levels without a leader.) Each level's output is composed with null-space projection
(``controllers.specs``). With several parallel envs the spaces are batched (``(num_envs,)`` or
``(num_envs, L)``). Actions may be Python ints, numpy or torch integer arrays; anything else,
a wrong shape, NaN or an index out of range raises ``ValueError`` saying what is allowed.

**Hold.** One policy step holds the chosen controllers for ``hold_steps`` control steps (default
2: a 10 Hz policy over the 20 Hz control loop, as the predecessor's 10 Hz policy), evaluating
them in closed loop every control step from the current EE state. The reward is the sum over
those control steps (ManiSkill's ``ActionRepeatWrapper`` convention); the hold ends early
when the episode terminates or truncates. With parallel envs an env that finishes inside a
hold keeps the observation, info and flags of its last valid control step (the other envs
run to the end of the hold). The env's time limit counts *control* steps: at k = 2 the
registered 120-step limit is 60 policy steps; pass ``max_episode_steps=120 * k`` to
``gym.make`` for the paper's 120 policy steps.

**Gripper.** Gripper controllers set a target that persists; at reset it is the set's default
(closed for button and block, whose controllers never open it; open for the door).

**Keypoints and axes.** Read from the keypoint provider (``keypoints.provider``) at reset and
then on a schedule: ``keypoint_refresh`` = "reset" | "policy_step" | "control_step". By
default it is the coarser of the task's schedule and the provider's: the button's box stays
put, so once at reset (as from one camera image); the block moves once pushed and the door's
handle turns and its panel swings while manipulated, so after every policy step (the targets
and axes then follow them within 0.1 s). The ground-truth provider can do every control step
(~0.2 ms a refresh on CPU); the default keeps the wrapper's cost small next to a control step.
A plain callable provider counts as expensive: reset only, unless it declares ``refresh``.
TAC (Manual) always uses the ground-truth targets.

**Tracking.** A provider that only runs at reset (one camera image: the descriptors, ψθ) gives
points that the object then carries away: the block tips, the handle turns. With
``track_object`` (the default whenever the provider is refreshed less often than the task's
schedule) the wrapper attaches the reset keypoints and axes to the object's frame
(``env.object_pose_matrix()``, the link the object axes are of) and moves them with it on the
task's schedule: the object's *pose* comes from the simulator state, as the candidate object
axes do in the paper; *where* on the object the keypoints are comes from the provider.

**Observation.** The task's state observation followed by what the policy needs to pick
controllers by their targets: the K keypoints relative to the TCP (K×3, metres, robot base
frame, which is world-aligned here) and the three candidate object axes (3×3, rows x, y, z of
the object frame, base frame). Relative keypoints are what the attractors act on (the same
numbers whatever the provider), and the axes give the directions of the axis controllers;
together they let one policy generalise across object sizes and poses. For dict
observations the two arrays are added as ``tac_keypoints`` (B, K, 3) and ``tac_object_axes``
(B, 3, 3) under ``obs["extra"]`` (or at the top level when there is no "extra").

**Info.** ``info["tac_controllers"]``: per env the tuple of active controller names by level
("none" for an empty level); ``info["tac_action"]``: the (num_envs, L) indices.

For SB3 and other single-env numpy libraries wrap the result in :class:`SB3Env`.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from tac_maniskill.controllers.action import EEActionConfig, ee_delta_to_action
from tac_maniskill.controllers.math import quaternion_to_matrix
from tac_maniskill.controllers.sets import SET_KINDS, TASKS, controller_set, named_controllers
from tac_maniskill.controllers.specs import (
    NONE_NAME,
    ControllerPlan,
    ControllerSet,
    ControllerSpec,
    EEState,
    Targets,
    candidate_axes,
)
from tac_maniskill.batching import masked_update
from tac_maniskill.keypoints.provider import (
    REFRESH_MODES,
    GroundTruthKeypoints,
    coarsest_refresh,
    provider_object_axes,
    provider_refresh,
    resolve_provider,
)

__all__ = ["TACWrapper", "SB3Env", "DEFAULT_ACTION_CONFIG"]

ControllersArg = Union[str, ControllerSet, Sequence[Union[str, ControllerSpec]]]

_PLAN_CACHE_SIZE = 512

DEFAULT_ACTION_CONFIG = EEActionConfig(max_translation=0.03)
"""The wrapper's ``pd_ee_delta_pose`` conversion: translation capped at 3 cm per control step
(instead of 5 cm). Near the reach limit, 4–5 cm commands combined with a rotation made the CPU
IK fail and freeze the arm for the rest of the episode (scripted door, complex handles: 8/15
solved at 5 cm, 10/15 at 3 cm; button and simple door unchanged at 15/15)."""


class _RobotFrame:
    """Conversions between the world frame and the robot base (root) frame.

    The root pose is read at reset (the base is fixed); with an identity root rotation, the
    usual case, the conversions are translations only.
    """

    def __init__(self, agent):
        self.agent = agent
        self.update()

    def update(self) -> None:
        root = self.agent.robot.root.pose
        self.p = root.p  # (B, 3)
        self.R = quaternion_to_matrix(root.q)  # (B, 3, 3), base -> world
        eye = torch.eye(3, dtype=self.R.dtype, device=self.R.device)
        self.identity = bool(torch.allclose(self.R, eye.expand_as(self.R), atol=1e-6))

    def points(self, x: torch.Tensor) -> torch.Tensor:
        """World points, (B, 3) or (B, K, 3), -> base frame."""
        if x.dim() == 2:
            d = x - self.p
            return d if self.identity else (d.unsqueeze(1) @ self.R).squeeze(1)
        d = x - self.p.unsqueeze(1)
        return d if self.identity else d @ self.R

    def vectors(self, v: torch.Tensor) -> torch.Tensor:
        """World vectors (B, 3) -> base frame."""
        return v if self.identity else (v.unsqueeze(1) @ self.R).squeeze(1)

    def matrices(self, m: torch.Tensor) -> torch.Tensor:
        """World-frame rotations / column-axis matrices (B, 3, 3) -> base frame."""
        return m if self.identity else self.R.transpose(1, 2) @ m


class TACWrapper(gym.Wrapper):
    """Discrete choice of object-centric task-axes controllers over a TAC task (module docstring).

    Args:
        env: a TAC task made with ``gym.make`` (any wrappers that keep the batched torch API),
            control mode ``pd_ee_delta_pose``.
        controllers: "manual", "keypoints", "keypoints+axes", a :class:`ControllerSet`, or a
            list of controller names (from the task's sets) and/or :class:`ControllerSpec`.
        keypoints: "ground_truth", "descriptor" or a provider callable ``(env, obs) -> (num_envs, K, 3)``.
        priority_levels: L, how many controllers one action composes (>= 1).
        hold_steps: control steps per policy step (>= 1).
        keypoint_refresh: None (the default schedule) or one of "reset", "policy_step",
            "control_step".
        track_object: move reset-time keypoints with the object's pose (*Tracking* above);
            None: whenever the provider is refreshed less often than the task's schedule.
        action_config: gains and caps of the ``pd_ee_delta_pose`` conversion
            (:data:`DEFAULT_ACTION_CONFIG`).
    """

    def __init__(
        self,
        env: gym.Env,
        controllers: ControllersArg = "keypoints+axes",
        keypoints: Any = "ground_truth",
        priority_levels: int = 1,
        hold_steps: int = 2,
        keypoint_refresh: Optional[str] = None,
        action_config: EEActionConfig = DEFAULT_ACTION_CONFIG,
        track_object: Optional[bool] = None,
    ):
        super().__init__(env)
        base = env.unwrapped
        self.base_env = base
        task = getattr(base, "TASK", None)
        if task not in TASKS:
            raise ValueError(f"TACWrapper needs a TAC task env (one of {list(TASKS)}); got {type(base).__name__}")
        mode = getattr(base, "control_mode", None)
        if mode != "pd_ee_delta_pose":
            raise ValueError(f"TACWrapper drives control_mode 'pd_ee_delta_pose'; the env uses {mode!r}")
        for name, value in (("priority_levels", priority_levels), ("hold_steps", hold_steps)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}={value!r}: expected an int >= 1")
        if keypoint_refresh is not None and keypoint_refresh not in REFRESH_MODES:
            raise ValueError(f"keypoint_refresh={keypoint_refresh!r}: allowed None or one of {list(REFRESH_MODES)}")
        self.task = task
        self.num_envs = base.num_envs
        self.device = base.device
        self.priority_levels = int(priority_levels)
        self.hold_steps = int(hold_steps)
        self.action_config = action_config
        self._frame = _RobotFrame(base.agent)

        provider = resolve_provider(keypoints)
        obs0 = getattr(base, "_init_raw_obs", None)
        num_kp = self._check_keypoints(provider(base, obs0), provider).shape[1]
        self.controllers = self._resolve_controllers(controllers, num_kp)
        if self.controllers.ground_truth_targets:
            if not (isinstance(keypoints, str) and keypoints == "ground_truth" or isinstance(keypoints, GroundTruthKeypoints)):
                raise ValueError(
                    f"the {self.controllers.name} set targets the ground-truth semantic points; "
                    "pass keypoints='ground_truth', or controllers='keypoints' to use this provider's keypoints"
                )
            provider = GroundTruthKeypoints()
        if num_kp < self.controllers.num_keypoints:
            raise ValueError(f"the keypoint provider returns {num_kp} keypoints; the {self.controllers.name} set needs {self.controllers.num_keypoints}")
        self.provider = provider
        self.num_keypoints = num_kp
        self.keypoint_refresh = keypoint_refresh or coarsest_refresh(self.controllers.refresh, provider_refresh(provider))
        finer = REFRESH_MODES.index(self.controllers.refresh) > REFRESH_MODES.index(self.keypoint_refresh)
        can_track = callable(getattr(base, "object_pose_matrix", None))
        if track_object and not can_track:
            raise ValueError(f"track_object=True needs env.object_pose_matrix(); {type(base).__name__} has none")
        #: schedule on which reset-time keypoints and axes follow the object's pose (None: off)
        self.track_refresh = self.controllers.refresh if (track_object if track_object is not None else (finer and can_track)) else None
        if self.track_refresh == "reset":
            self.track_refresh = None
        #: keypoint-free curl attractors circle the object frame's origin (read with the targets)
        self._needs_origin = any(c.variant == "curl_origin" for c in self.controllers)
        if self._needs_origin and not can_track:
            raise ValueError(f"keypoint-free curl attractors need env.object_pose_matrix(); {type(base).__name__} has none")
        self._attached: Optional[tuple[torch.Tensor, torch.Tensor]] = None  # (keypoints, axes) in the object frame
        n = len(self.controllers)
        self._names = self.controllers.names + [NONE_NAME]
        if self.priority_levels == 1:
            self.single_action_space = spaces.Discrete(n)
        else:
            self.single_action_space = spaces.MultiDiscrete([n] + [n + 1] * (self.priority_levels - 1))
        if self.num_envs == 1:
            self.action_space = self.single_action_space
        else:  # gymnasium's batch_space turns a MultiDiscrete into an integer Box
            if self.priority_levels == 1:
                self.action_space = spaces.MultiDiscrete([n] * self.num_envs)
            else:
                self.action_space = spaces.MultiDiscrete(np.tile(self.single_action_space.nvec, (self.num_envs, 1)))
        self.single_observation_space = self._extend_space(base.single_observation_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        self._gripper = torch.full((self.num_envs, 1), float(self.controllers.default_gripper), device=self.device)
        self._targets: Optional[Targets] = None
        self._plans: OrderedDict[bytes, ControllerPlan] = OrderedDict()
        self._single_actions = [np.full((1, 1), c, dtype=np.int64) for c in range(n)]
        self._last_obs = obs0

    # ------------------------------------------------------------------ construction helpers
    def _resolve_controllers(self, controllers: ControllersArg, num_kp: int) -> ControllerSet:
        if isinstance(controllers, ControllerSet):
            if controllers.task != self.task:
                raise ValueError(f"the controller set is for {controllers.task!r}, the env is {self.task!r}")
            return controllers
        if isinstance(controllers, str):
            if controllers not in SET_KINDS:
                raise ValueError(f"unknown controller set {controllers!r}; allowed {list(SET_KINDS)}, a ControllerSet or a list of names")
            return controller_set(controllers, self.task, num_kp if controllers == "keypoints+axes" else None)
        if not isinstance(controllers, (list, tuple)):
            raise ValueError(
                f"controllers={controllers!r}: allowed {', '.join(map(repr, SET_KINDS))}, a ControllerSet or a list of "
                "controller names (from the task's sets) and/or ControllerSpecs"
            )
        items = list(controllers)
        if not items:
            raise ValueError("controllers: an empty list; give at least one controller")
        valid = named_controllers(self.task, num_kp)
        specs = []
        for item in items:
            if isinstance(item, ControllerSpec):
                specs.append(item)
            elif isinstance(item, str) and item in valid:
                specs.append(valid[item])
            else:
                raise ValueError(f"unknown controller {item!r} for {self.task}; valid names: {list(valid)}")
        default = controller_set("keypoints+axes", self.task, num_kp)
        return ControllerSet(
            "custom", self.task, tuple(specs), num_kp, default_gripper=default.default_gripper, refresh=default.refresh
        )

    def _check_keypoints(self, kp: Any, provider) -> torch.Tensor:
        if not isinstance(kp, torch.Tensor) or kp.dim() != 3 or kp.shape[0] != self.num_envs or kp.shape[2] != 3 or kp.shape[1] < 1:
            shape = tuple(kp.shape) if hasattr(kp, "shape") else type(kp).__name__
            raise ValueError(f"keypoint provider {provider!r} returned {shape}; expected a torch tensor (num_envs={self.num_envs}, K, 3)")
        return kp

    def _extend_space(self, space: gym.Space) -> gym.Space:
        k = self.num_keypoints
        if isinstance(space, spaces.Box):
            if len(space.shape) != 1:
                raise ValueError(f"TACWrapper extends flat state observations or dicts; got a Box of shape {space.shape}")
            extra = 3 * k + 9
            low = np.concatenate([space.low, np.full(extra, -np.inf, dtype=space.dtype)])
            high = np.concatenate([space.high, np.full(extra, np.inf, dtype=space.dtype)])
            return spaces.Box(low, high, dtype=space.dtype)
        if isinstance(space, spaces.Dict):
            new = dict(
                tac_keypoints=spaces.Box(-np.inf, np.inf, (k, 3), np.float32),
                tac_object_axes=spaces.Box(-np.inf, np.inf, (3, 3), np.float32),
            )
            d = dict(space.spaces)
            if isinstance(d.get("extra"), spaces.Dict):
                d["extra"] = spaces.Dict({**d["extra"].spaces, **new})
            else:
                d.update(new)
            return spaces.Dict(d)
        raise ValueError(f"TACWrapper extends Box or Dict observations; got {type(space).__name__}")

    # ------------------------------------------------------------------ targets and state
    def _refresh_targets(self, obs: Any, rows=None) -> None:
        """Read keypoints and object axes from the provider into the base frame (in place after
        the first call; ``rows``: only those envs, after a partial reset)."""
        base = self.base_env
        kp = self._frame.points(self._check_keypoints(self.provider(base, obs), self.provider))
        axes = self._frame.matrices(provider_object_axes(self.provider, base, obs))
        self._set_targets(kp, axes, rows)
        if self.track_refresh is not None:
            T = self._object_pose()
            R, t = T[:, :3, :3], T[:, :3, 3]
            local_kp = (kp.to(torch.float32) - t.unsqueeze(1)) @ R  # R^T (p - t), per keypoint
            local_axes = R.transpose(1, 2) @ axes.to(torch.float32)
            if self._attached is None or rows is None:
                self._attached = (local_kp, local_axes)
            else:
                self._attached[0][rows] = local_kp[rows]
                self._attached[1][rows] = local_axes[rows]

    def _object_pose(self) -> torch.Tensor:
        """The object's pose (B, 4, 4) in the robot base frame."""
        T = self.base_env.object_pose_matrix()
        out = T.clone()
        out[:, :3, 3] = self._frame.points(T[:, :3, 3])
        out[:, :3, :3] = self._frame.matrices(T[:, :3, :3])
        return out

    def _track_targets(self) -> None:
        """Move the reset-time keypoints and axes with the object (see *Tracking*)."""
        T = self._object_pose()
        R, t = T[:, :3, :3], T[:, :3, 3]
        local_kp, local_axes = self._attached
        self._set_targets(local_kp @ R.transpose(1, 2) + t.unsqueeze(1), R @ local_axes)

    def _set_targets(self, kp: torch.Tensor, axes: torch.Tensor, rows=None) -> None:
        origin = self._object_pose()[:, :3, 3].to(torch.float32) if self._needs_origin else None
        if self._targets is None:
            self._targets = Targets(kp.to(torch.float32), candidate_axes(axes.to(torch.float32)), origin)
        elif rows is None:
            self._targets.keypoints.copy_(kp)
            self._targets.axes[:, 3:] = axes.transpose(1, 2)
            if origin is not None:
                self._targets.origin.copy_(origin)
        else:
            self._targets.keypoints[rows] = kp[rows].to(torch.float32)
            self._targets.axes[rows, 3:] = axes[rows].transpose(1, 2).to(torch.float32)
            if origin is not None:
                self._targets.origin[rows] = origin[rows]

    def _ee_state(self, plan: ControllerPlan) -> EEState:
        raw = self.base_env.agent.tcp.pose.raw_pose
        state = EEState(self._frame.points(raw[:, :3]))
        if plan.needs_rotation:
            state.rotation = self._frame.matrices(quaternion_to_matrix(raw[:, 3:]))
        if plan.needs_force:
            state.force = -self._frame.vectors(self.base_env.ee_contact_force())
        return state

    def _augment(self, obs: Any) -> Any:
        tcp = self._frame.points(self.base_env.agent.tcp.pose.p)
        kp_rel = self._targets.keypoints - tcp.unsqueeze(1)
        axes = self._targets.axes[:, 3:]
        if isinstance(obs, torch.Tensor):
            return torch.cat([obs, kp_rel.reshape(self.num_envs, -1).to(obs.dtype), axes.reshape(self.num_envs, 9).to(obs.dtype)], dim=-1)
        obs = dict(obs)
        target = obs
        if isinstance(obs.get("extra"), dict):
            target = obs["extra"] = dict(obs["extra"])
        target["tac_keypoints"] = kp_rel
        target["tac_object_axes"] = axes
        return obs

    # ------------------------------------------------------------------ actions
    def _parse_action(self, action: Any) -> np.ndarray:
        """The action as a (num_envs, L) int64 array of controller indices, validated."""
        b, L, n = self.num_envs, self.priority_levels, len(self.controllers)
        if isinstance(action, (bool, np.bool_)):
            raise ValueError(f"action {action!r} is a bool; expected integer controller indices")
        if b == 1 and L == 1 and isinstance(action, (int, np.integer)):  # the common single-env case
            if not 0 <= action < n:
                raise ValueError(f"action index {action} at the top priority level is out of range: allowed 0..{n - 1} ({n} controllers)")
            return self._single_actions[int(action)]
        if isinstance(action, torch.Tensor):
            arr = action.detach().cpu().numpy()
        elif isinstance(action, (int, float, np.integer, np.floating, np.ndarray, list, tuple)):
            arr = np.asarray(action)
        else:
            raise ValueError(f"action {action!r} of type {type(action).__name__}: expected an int, or a numpy / torch integer array")
        if arr.dtype.kind == "f" and np.isnan(arr).any():
            raise ValueError(f"action {action!r} contains NaN; expected integer controller indices")
        if arr.dtype.kind not in "iu":
            raise ValueError(f"action {action!r} has dtype {arr.dtype}; expected integer controller indices (int32/int64)")
        if L == 1:
            allowed = [(b,), (b, 1)] + ([()] if b == 1 else [])
        else:
            allowed = [(b, L)] + ([(L,)] if b == 1 else [])
        if arr.shape not in allowed:
            raise ValueError(f"action {action!r} has shape {arr.shape}; allowed shapes {allowed} (num_envs={b}, priority_levels={L})")
        arr = arr.astype(np.int64).reshape(b, L)
        top, rest = arr[:, 0], arr[:, 1:]
        if (top < 0).any() or (top >= n).any():
            bad = top[(top < 0) | (top >= n)][0]
            raise ValueError(f"action index {bad} at the top priority level is out of range: allowed 0..{n - 1} ({n} controllers)")
        if rest.size and ((rest < 0).any() or (rest > n).any()):
            bad = rest[(rest < 0) | (rest > n)][0]
            raise ValueError(f"action index {bad} at a lower priority level is out of range: allowed 0..{n} ({n} = none)")
        return arr

    def _plan(self, idx: np.ndarray) -> ControllerPlan:
        key = idx.tobytes()
        plan = self._plans.get(key)
        if plan is None:
            plan = ControllerPlan(self.controllers.controllers, idx, self.device)
            self._plans[key] = plan
            if len(self._plans) > _PLAN_CACHE_SIZE:
                self._plans.popitem(last=False)
        else:
            self._plans.move_to_end(key)
        return plan

    @property
    def targets(self) -> Targets:
        """The targets the controllers use now: keypoints (num_envs, K, 3) and candidate axes
        (num_envs, 6, 3), robot base frame (do not modify)."""
        if self._targets is None:
            raise RuntimeError("call reset() first")
        return self._targets

    def controller_names(self, idx: np.ndarray) -> list[tuple[str, ...]]:
        """Names of the controllers in a (num_envs, L) index array, per env."""
        return [tuple(self._names[c] for c in row) for row in idx.tolist()]

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        env_idx = None if not options else options.get("env_idx")
        rows = None if env_idx is None else torch.as_tensor(env_idx, device=self.device)
        self._frame.update()
        if rows is None:
            self._gripper.fill_(float(self.controllers.default_gripper))
        else:
            self._gripper[rows] = float(self.controllers.default_gripper)
        self._refresh_targets(obs, rows)
        self._last_obs = obs
        return self._augment(obs), info

    def _control_step(self, plan: ControllerPlan):
        if plan.needs_targets:
            dx, dR = plan.evaluate(self._ee_state(plan), self._targets)
        else:
            dx, dR = torch.zeros(self.num_envs, 3, device=self.device), None
        if not plan.needs_rotation:
            dR = None  # no rotation controller in the plan: its δR is zero, skip the conversion
        action = ee_delta_to_action(dx, dR, self._gripper, self.action_config)
        return self.env.step(action)

    def step(self, action):
        if self._targets is None:
            raise RuntimeError("call reset() before step()")
        idx = self._parse_action(action)
        plan = self._plan(idx)
        plan.apply_gripper(self._gripper)
        obs, reward, terminated, truncated, info = self._control_step(plan)
        done = terminated | truncated
        for _ in range(self.hold_steps - 1):
            if done.all():
                break
            if self.keypoint_refresh == "control_step":
                self._refresh_targets(obs)
            elif self.track_refresh == "control_step":
                self._track_targets()
            new_obs, new_reward, new_term, new_trunc, new_info = self._control_step(plan)
            live = ~done
            if live.all():
                obs, info, terminated, truncated = new_obs, new_info, new_term, new_trunc
                reward = reward + new_reward
            else:
                obs = masked_update(obs, new_obs, live)
                info = masked_update(info, new_info, live)
                reward = reward + torch.where(live, new_reward, torch.zeros_like(new_reward))
                terminated = torch.where(live, new_term, terminated)
                truncated = torch.where(live, new_trunc, truncated)
            done = terminated | truncated
        if self.keypoint_refresh != "reset":
            self._refresh_targets(obs)
        elif self.track_refresh is not None:
            self._track_targets()
        self._last_obs = obs
        info["tac_controllers"] = self.controller_names(idx)
        info["tac_action"] = torch.as_tensor(idx, device=self.device)
        return self._augment(obs), reward, terminated, truncated, info


class SB3Env(gym.Wrapper):
    """One TACWrapper env as a plain gymnasium env with numpy, unbatched data (for SB3).

    Observations are float32 numpy arrays (or dicts of them) of ``single_observation_space``;
    actions are ints or (L,) int arrays of ``single_action_space``; reward a float,
    terminated / truncated Python bools, and info numpy values (``tac_controllers`` the tuple
    of active names). Passes ``stable_baselines3.common.env_checker.check_env``.
    """

    def __init__(self, env: TACWrapper):
        super().__init__(env)
        tac = env if isinstance(env, TACWrapper) else None
        num_envs = env.get_wrapper_attr("num_envs") if tac is None else tac.num_envs
        if num_envs != 1:
            raise ValueError(f"SB3Env wraps a single env; this one has num_envs={num_envs}")
        self.observation_space = env.get_wrapper_attr("single_observation_space")
        self.action_space = env.get_wrapper_attr("single_action_space")

    @staticmethod
    def _unbatch(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: SB3Env._unbatch(v) for k, v in x.items()}
        if isinstance(x, torch.Tensor):
            x = x.detach().cpu().numpy()
        if isinstance(x, np.ndarray) and x.ndim >= 1 and x.shape[0] == 1:
            return x[0]
        if isinstance(x, list) and len(x) == 1:
            return x[0]
        return x

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._unbatch(obs), self._unbatch(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return (
            self._unbatch(obs),
            float(self._unbatch(reward)),
            bool(self._unbatch(terminated)),
            bool(self._unbatch(truncated)),
            self._unbatch(info),
        )

    def render(self):
        frame = self.env.render()
        return self._unbatch(frame)
