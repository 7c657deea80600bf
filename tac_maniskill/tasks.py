"""The task registry: one record per env id with everything that is set per task.

Adding a task means one env file (``tac_maniskill/envs``), its asset generator and one
:class:`Task` entry in :data:`REGISTRY` here; the training, evaluation, controller, scripted,
descriptor and report code read the per-task values from this registry. The module imports
nothing of the package but the PPO settings record, so any module can import it.

    from tac_maniskill.tasks import task
    task("TAC-DoorOpen-v1").episode_policy_steps  # 240
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from tac_maniskill.rl.ppo_settings import PPOSettings

__all__ = ["Task", "REGISTRY", "ENV_IDS", "TASK_KEYS", "task", "task_by_key"]


@dataclass(frozen=True)
class Task:
    """What is set per task (env id)."""

    env_id: str
    task: str  #: the env's ``TASK``: key of its variation files and controller sets
    family: str  #: object (asset and descriptor) family: button, block, door
    default_group: str  #: the variation group an env is made with by default (the env's ``DEFAULT_GROUP``)
    episode_policy_steps: int  #: the paper's episode, policy steps (10 Hz)
    priority_levels: int  #: TAC controllers a policy composes per step by default
    ppo: PPOSettings  #: the paper's PPO settings (Table III)
    budget: int  #: policy steps of a training run by default, shared by every method
    gains: Mapping[str, float] = field(hash=False)  #: ``controllers.Gains`` fields that differ from its defaults
    refresh: str = "reset"  #: when the keypoint targets and object axes are read (``REFRESH_MODES``)
    default_gripper: str = "closed"  #: "open" or "closed": the gripper while no gripper controller acts
    keypoint_names: tuple[str, ...] = ()  #: the env's semantic keypoints, in ``kp0, kp1, ...`` order
    #: REINFORCE: policy steps without progress after which a training episode stops (0: never)
    reinforce_stall_patience: int = 0
    #: REINFORCE: ... and only while the TCP is farther than this from the object (m; 0: anywhere)
    reinforce_stall_far: float = 0.0
    #: the paper's Table I: success on 15 held-out variations, (mean, std) over 5 seeds, per method
    paper: Mapping[str, tuple[float, float]] = field(default_factory=dict, hash=False)
    #: the env's measures (``info`` keys, the dense reward's distance / angle terms) whose best
    #: value over an episode shows progress its return hides (the return sums differences, so a
    #: hand that reaches the handle and leaves it again scores nothing): name -> "min" or "max";
    #: ``train_ppo`` logs them per episode as ``rollout/best_<name>``
    progress_measures: Mapping[str, str] = field(default_factory=dict, hash=False)


# Force gains: the arm is position controlled, and pressing on a rigid surface it measured about
# 4.7 kN/m between the commanded offset and the contact force (1 cm -> ~45 N). The admittance
# law dx = k_f (f_d - f) is stable only for k_f * 4700 < 1, so k_f = 1.5e-4 m/N (k_f K ~ 0.7).
# In free space the EE then moves k_f * f_d per control step (commanded; the arm achieves ~0.4
# of it), and against a rigid surface it settles at f ~ f_d * k_f K / (1 + k_f K) ~ 0.41 f_d.
#
# Priority levels. The block needs two: a deep block tips only when the finger rises while it
# pushes (``force(x_obj)`` with ``force(z_obj)`` in its null space, see tac_maniskill.scripted).
# The door's scripted solver composes up to four; cut to chunks of two it solved 6/6 training
# doors in 86–139 of the 240 policy steps, cut to one 5/6 in 198–240 (the pull must keep the
# lever turned down), so the door trains with two. The button trains with one.
#
# Keypoint refresh: the box and button stay where they are: keypoints read once, as from a
# camera image at reset; the block moves once pushed, the handle turns and the door swings
# while manipulated: the targets and object axes follow them (after every policy step, i.e.
# within 0.1 s).
#
# Budget: enough for discrete PPO from scratch.
#
# REINFORCE stall stops (tac_maniskill.reinforce.rollouts): measured on 48 episodes of a fresh ψθ
# each (bench_reinforce.py --check-stall), on the block the stopped returns give the gradient
# of the full ones (cosine 0.9999). On the door an ungated stop cut 5 of 8 successes of the
# three-family clone (the grasp and the turn against the latch are long stretches without shaping
# progress); stopping only while the TCP is over 10 cm from the handle's middle cut none of 5
# (the simple-handle policy; none of 12 with the shipped two-level clone), stopped 28 of 48
# episodes (229 -> 156 policy steps an episode; 210 -> 153) and kept the gradient (cosine 0.9993;
# 0.9953). docs/experiments.md, "The cost of an iteration".
REGISTRY: dict[str, Task] = {
    t.env_id: t
    for t in (
        Task("TAC-ButtonPress-v1", task="button_press", family="button", default_group="default",
             episode_policy_steps=120, priority_levels=1, ppo=PPOSettings(), budget=100_000,
             gains={"f_d": 40.0, "k_f": 1.5e-4},  # ~16 N on the box; the button needs < 7 N
             refresh="reset", default_gripper="closed", keypoint_names=("button_center", "button_rim"),
             paper={"ee_space": (0.98, 0.01), "tac_manual": (1.0, 0.0), "tac_keypoints_axes": (1.0, 0.0)},
             progress_measures={"tcp_to_button": "min", "press_fraction": "max"}),
        Task("TAC-BlockTumble-v1", task="block_tumble", family="block", default_group="default",
             episode_policy_steps=120, priority_levels=2, ppo=PPOSettings(vf_coef=0.1), budget=500_000,
             gains={"f_d": 100.0, "k_f": 1.5e-4},  # 1.5 cm/step free; a 0.3 kg block tips at a few N
             refresh="policy_step", default_gripper="closed",
             keypoint_names=tuple(f"near_edge_{i}" for i in range(5)) + tuple(f"top_center_{i}" for i in range(5)),
             reinforce_stall_patience=40,
             paper={"ee_space": (0.487, 0.26), "tac_manual": (0.96, 0.03), "tac_keypoints_axes": (0.932, 0.04)},
             progress_measures={"tcp_to_block": "min", "tumble_angle": "min"}),
        Task("TAC-DoorOpen-v1", task="door_open", family="door", default_group="simple",
             episode_policy_steps=240, priority_levels=2, ppo=PPOSettings(n_steps=240, ent_coef=0.01, n_minibatches=40),
             budget=1_000_000, gains={"f_d": 80.0, "k_f": 1.5e-4, "curl_speed": 0.015},  # 1.2 cm/step pull
             refresh="policy_step", default_gripper="open",
             keypoint_names=("handle_root", "handle_middle", "handle_end", "handle_top"),
             reinforce_stall_patience=40, reinforce_stall_far=0.10,
             paper={"ee_space": (0.0, 0.0), "tac_manual": (0.97, 0.01), "tac_keypoints_axes": (0.94, 0.05)},
             progress_measures={"tcp_to_handle": "min", "handle_angle": "max", "door_angle": "max"}),
    )
}

ENV_IDS: tuple[str, ...] = tuple(REGISTRY)
#: the task keys (env ``TASK``), in the order of :data:`ENV_IDS`
TASK_KEYS: tuple[str, ...] = tuple(t.task for t in REGISTRY.values())
_BY_KEY = {t.task: t for t in REGISTRY.values()}


def task(env_id: str) -> Task:
    """The record of ``env_id``; ValueError naming the known ones."""
    try:
        return REGISTRY[env_id]
    except KeyError:
        raise ValueError(f"unknown env id {env_id!r}; allowed {list(ENV_IDS)}") from None


def task_by_key(key: str) -> Task:
    """The record of the task whose env ``TASK`` is ``key`` (e.g. "door_open")."""
    try:
        return _BY_KEY[key]
    except KeyError:
        raise ValueError(f"unknown task {key!r}; allowed {list(TASK_KEYS)}") from None
