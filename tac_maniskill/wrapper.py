"""TACWrapper: a discrete policy action picks task-axes controllers that drive ``pd_ee_delta_pose``.

    env = gym.make("TAC-DoorOpen-v1", obs_mode="state")
    env = TACWrapper(env, controllers="keypoints+axes", priority_levels=2)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step([0, 51])   # gripper(open), level 2 empty

**Action.** With one priority level the action space is ``Discrete(N)``, N the set size. With
L levels it is ``MultiDiscrete([N, N+1, …, N+1])``: level 0 (highest priority) picks one of
the N controllers, each lower level one of them or N = "none" (``controllers.choice``). Each
level's output is composed with null-space projection (``controllers.plan``). With several
parallel envs the spaces are batched (``(num_envs,)`` or ``(num_envs, L)``). Actions may be
Python ints, numpy or torch integer arrays; anything else, a wrong shape, NaN or an index out
of range raises ``ValueError`` saying what is allowed.

**Hold.** One policy step holds the chosen controllers for ``hold_steps`` control steps (default
2: a 10 Hz policy over the 20 Hz control loop, as the predecessor's 10 Hz policy), evaluating
them in closed loop every control step from the current EE state (``tac_maniskill.hold``, the
loop the ``ee_space`` baseline holds its actions with too). The reward is the sum over those
control steps (ManiSkill's ``ActionRepeatWrapper`` convention); the hold ends early when the
episode terminates or truncates. With parallel envs an env that finishes inside a hold keeps
the observation, info and flags of its last valid control step (the other envs run to the end
of the hold). The env's time limit counts *control* steps: at k = 2 the registered 120-step
limit is 60 policy steps; pass ``max_episode_steps=120 * k`` to ``gym.make`` for the paper's
120 policy steps.

**Gripper.** Gripper controllers set a target that persists; at reset it is the set's default
(closed for button and block, whose controllers never open it; open for the door).

**Keypoints and axes** come from a :class:`~tac_maniskill.targets.TargetSource`: read from the
keypoint provider (``keypoints.provider``) at reset and then on a schedule, ``keypoint_refresh``
= "reset" | "policy_step" | "control_step". By default it is the coarser of the task's
schedule and the provider's: the button's box stays put, so once at reset (as from one camera
image); the block moves once pushed and the door's handle turns and its panel swings while
manipulated, so after every policy step (the targets and axes then follow them within 0.1 s).
The ground-truth provider can do every control step (~0.2 ms a refresh on CPU); the default
keeps the wrapper's cost small next to a control step. A plain callable provider counts as
expensive: reset only, unless it declares ``refresh``. TAC (Manual) always uses the
ground-truth targets.

**Tracking.** A provider that only runs at reset (one camera image: the descriptors, ψθ) gives
points that the object then carries away: the block tips, the handle turns. With
``track_object`` (the default whenever the provider is refreshed less often than the task's
schedule) the reset keypoints and axes are attached to the object's frame
(``env.object_pose_matrix()``) and move with it on the task's schedule (``tac_maniskill.targets``).

**Observation.** The task's state observation followed by what the policy needs to pick
controllers by their targets: the K keypoints relative to the TCP (K×3, metres, robot base
frame, which is world-aligned here) and the three candidate object axes x, y, z of the object
frame (base frame) as the rows of a 3×3 block, i.e. the transpose of the column matrix
``Targets.object_axes``, flattened row by row (the layout the shipped policies read).
Relative keypoints are what the attractors act on (the same numbers whatever the provider),
and the axes give the directions of the axis controllers; together they let one policy
generalise across object sizes and poses. For dict observations the two arrays are added as
``tac_keypoints`` (B, K, 3) and ``tac_object_axes`` (B, 3, 3, one axis a row, as in the flat
observation) under ``obs["extra"]`` (or at the top level when there is no "extra").

**Hidden keypoints at reset.** A provider that reads one camera image can find a keypoint's part
hidden in it: at the robot's reset pose the hand is a few centimetres above the button and,
from the fixed camera, hides part of its cap (up to 43 % of the cap's pixels over 400 training
resets), very rarely all of it. Such a reset (the provider raises
:class:`~tac_maniskill.keypoints.provider.KeypointNotFoundError`) is drawn again, unseeded so
the env's own RNG continues deterministically, up to ``keypoint_redraws`` times (then the error
is raised); ``info["tac_reset_redraws"]`` says how many a reset took and ``reset_redraws``
counts them over the wrapper's life.

**Info.** ``info["tac_controllers"]``: per env the tuple of active controller names by level
("none" for an empty level); ``info["tac_action"]``: the (num_envs, L) indices.

**Parts.** :class:`TACWrapper` composes a :class:`~tac_maniskill.targets.TargetSource` (the
targets), a :class:`~tac_maniskill.controllers.choice.ControllerChoice` (the action space and
the :class:`~tac_maniskill.controllers.plan.ControllerPlan` of an action) and
:func:`~tac_maniskill.hold.hold`; itself it only holds the gripper target and extends the
observation. For SB3 and other single-env numpy libraries wrap the result in :class:`SB3Env`.
"""

from __future__ import annotations

import warnings
from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from tac_maniskill.controllers.action import EEActionConfig, ee_delta_to_action
from tac_maniskill.controllers.choice import ControllerChoice
from tac_maniskill.controllers.plan import ControllerPlan, Targets
from tac_maniskill.controllers.sets import TASKS, ControllersArg, resolve_controllers
from tac_maniskill.hold import hold
from tac_maniskill.keypoints.provider import REFRESH_MODES, KeypointNotFoundError, resolve_provider
from tac_maniskill.targets import TargetSource, check_keypoints

__all__ = ["TACWrapper", "SB3Env", "DEFAULT_ACTION_CONFIG", "KEYPOINT_REDRAWS"]

DEFAULT_ACTION_CONFIG = EEActionConfig(max_translation=0.03)
"""The wrapper's ``pd_ee_delta_pose`` conversion: translation capped at 3 cm per control step
(instead of 5 cm). Near the reach limit, 4–5 cm commands combined with a rotation made the CPU
IK fail and freeze the arm for the rest of the episode (scripted door, complex handles: 8/15
solved at 5 cm, 10/15 at 3 cm; button and simple door unchanged at 15/15)."""

KEYPOINT_REDRAWS = 3
"""Default ``TACWrapper(keypoint_redraws=)``: a reset whose image gives the provider no
trustworthy keypoint (``KeypointNotFoundError``: e.g. the part hidden) is drawn again at most this
often (*Hidden keypoints at reset*)."""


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
        keypoint_redraws: how many times a reset whose image hides a keypoint's part is drawn
            again before the provider's error is raised (*Hidden keypoints at reset* above; >= 0).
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
        keypoint_redraws: int = KEYPOINT_REDRAWS,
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
        if isinstance(keypoint_redraws, bool) or not isinstance(keypoint_redraws, (int, np.integer)) or keypoint_redraws < 0:
            raise ValueError(f"keypoint_redraws must be an int >= 0, got {keypoint_redraws!r}")
        self.keypoint_redraws = int(keypoint_redraws)
        self.reset_redraws = 0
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

        provider = resolve_provider(keypoints)
        num_kp = check_keypoints(provider(base, getattr(base, "_init_raw_obs", None)), provider, self.num_envs).shape[1]
        self.controllers = resolve_controllers(controllers, task, num_kp)
        #: the targets: provider, refresh schedule, tracking, robot base frame
        self.target_source = TargetSource.for_controllers(base, keypoints, provider, self.controllers, num_kp, keypoint_refresh, track_object)
        self.num_keypoints = num_kp
        #: the action space and the plan of an action
        self.choice = ControllerChoice(self.controllers, self.num_envs, self.priority_levels, self.device)
        self.single_action_space = self.choice.single_action_space
        self.action_space = self.choice.action_space
        self.single_observation_space = self._extend_space(base.single_observation_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        #: (num_envs, 1) gripper target, persists between policy steps (replaced, never written into)
        self._gripper = self._default_gripper()

    # ------------------------------------------------------------------ what the parts hold
    @property
    def provider(self):
        """The keypoint provider the targets are read from."""
        return self.target_source.provider

    @property
    def keypoint_refresh(self) -> str:
        """When the provider is read again after reset: "reset", "policy_step" or "control_step"."""
        return self.target_source.keypoint_refresh

    @property
    def track_refresh(self) -> Optional[str]:
        """When the reset-time targets follow the object's pose (None: never)."""
        return self.target_source.track_refresh

    @property
    def targets(self) -> Targets:
        """The targets the controllers use now: keypoints (num_envs, K, 3) and candidate axes
        (num_envs, 3, 6, columns), robot base frame (do not modify)."""
        return self.target_source.targets

    @property
    def gripper(self) -> torch.Tensor:
        """The (num_envs, 1) gripper target the controllers hold (−1 closed, +1 open)."""
        return self._gripper

    def controller_names(self, idx: np.ndarray) -> list[tuple[str, ...]]:
        """Names of the controllers in a (num_envs, L) index array, per env."""
        return self.choice.names(idx)

    # ------------------------------------------------------------------ observation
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

    def _augment(self, obs: Any) -> Any:
        targets, frame = self.target_source.targets, self.target_source.frame
        tcp = frame.points(self.base_env.agent.tcp.pose.p)
        kp_rel = targets.keypoints - tcp.unsqueeze(1)
        axes = targets.object_axes.transpose(1, 2)  # one axis a row (module docstring)
        if isinstance(obs, torch.Tensor):
            return torch.cat([obs, kp_rel.reshape(self.num_envs, -1).to(obs.dtype), axes.reshape(self.num_envs, 9).to(obs.dtype)], dim=-1)
        obs = dict(obs)
        target = obs
        if isinstance(obs.get("extra"), dict):
            target = obs["extra"] = dict(obs["extra"])
        target["tac_keypoints"] = kp_rel
        target["tac_object_axes"] = axes.contiguous()  # a copy: the targets change in place
        return obs

    # ------------------------------------------------------------------ gym API
    def _default_gripper(self) -> torch.Tensor:
        return torch.full((self.num_envs, 1), float(self.controllers.default_gripper), device=self.device)

    def reset(self, *, seed=None, options=None):
        env_idx = None if not options else options.get("env_idx")
        rows = None if env_idx is None else torch.as_tensor(env_idx, device=self.device)
        for redraw in range(self.keypoint_redraws + 1):
            obs, info = self.env.reset(seed=seed if redraw == 0 else None, options=options)
            try:
                self.target_source.reset(obs, rows)
                break
            except KeypointNotFoundError as err:
                if redraw == self.keypoint_redraws:
                    raise
                self.reset_redraws += 1
                warnings.warn(f"reset drawn again ({redraw + 1} of at most {self.keypoint_redraws}): {err}", stacklevel=2)
        if rows is None:
            self._gripper = self._default_gripper()
        else:
            gripper = self._gripper.clone()
            gripper[rows] = float(self.controllers.default_gripper)
            self._gripper = gripper
        info["tac_reset_redraws"] = redraw
        return self._augment(obs), info

    def _control_step(self, plan: ControllerPlan):
        """One control step: the plan evaluated at the current EE state, sent as ``pd_ee_delta_pose``."""
        if plan.needs_targets:
            src = self.target_source
            dx, dR = plan.evaluate(src.frame.ee_state(self.base_env, plan.needs_rotation, plan.needs_force), src.targets)
        else:
            dx, dR = torch.zeros(self.num_envs, 3, device=self.device), None
        if not plan.needs_rotation:
            dR = None  # no rotation controller in the plan: its δR is zero, skip the conversion
        action = ee_delta_to_action(dx, dR, self._gripper, self.action_config)
        return self.env.step(action)

    def step(self, action):
        src = self.target_source
        if not src.ready:
            raise RuntimeError("call reset() before step()")
        idx = self.choice.parse(action)
        plan = self.choice.plan(idx)
        self._gripper = plan.gripper_command(self._gripper)
        obs, reward, terminated, truncated, info = hold(lambda: self._control_step(plan), self.hold_steps, src.after_control_step)
        src.after_policy_step(obs)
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

    @property
    def tac(self) -> TACWrapper:
        """The TACWrapper this env unbatches (its targets, provider, controllers; what
        ``tac_maniskill.scripted.run_episode`` drives)."""
        env = self.env
        while not isinstance(env, TACWrapper):
            if not isinstance(env, gym.Wrapper):
                raise AttributeError(f"no TACWrapper under this SB3Env (reached {type(env).__name__})")
            env = env.env
        return env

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
