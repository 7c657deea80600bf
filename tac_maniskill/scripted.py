"""Scripted closed-loop solvers over named TAC (Keypoints+Axes) controllers.

Each task has a small state machine (a :class:`Script`) that picks, every policy step, an
ordered tuple of controllers *by name* from the Keypoints+Axes set (ground-truth keypoints) and
sends it through :class:`tac_maniskill.TACWrapper`; the phase changes read the simulator state
(TCP pose, keypoints, handle and door angles). It shows that the wrapper's action space can do
each task; it is not a learned policy. ``controller_set="manual"`` sends the same plans through
TAC (Manual)'s sets instead (the block's lines up sideways with ``pos(y_obj)@kp2``), to check
that those sets can do the task too.

:func:`solve` runs a script on variations of a split (``baselines/scripted_tac.py`` is its
command line); :func:`run_episode` runs one episode, optionally recording the steps
(demonstrations for behaviour cloning) or executing another actor's actions (DAgger), and
:func:`chunk_plan` cuts a plan to fewer priority levels.

One module of about 500 lines: the three tasks' phase machines are read side by side (they
share :class:`Script` and the view of the state) with the runner that sends their plans.

Strategies (kp indices as in ``tac_maniskill.controllers.sets``):

* **button** (2 levels): line up over the button centre in the box-top plane
  (``pos(x_obj)@kp0``, ``pos(y_obj)@kp0``), then press (``force(-z_obj)``) while the
  error-axis attractor keeps the TCP centred in the null space of the press axis.
* **block** (2 levels): with the TCP behind the block's near face, descend to the near-edge
  row's height (``force(z_obj)@kp2`` with ``force(y_obj)@kp2``; that row is on the near face
  just under the top edge), push toward the top centre (``force(x_obj)@kp7``) and, once the
  finger touches the face, rise toward the top's height while pushing (``force(z_obj)@kp7`` in
  the push's null space). The rise matters: the Panda's finger pads (friction 2.0) grip the
  face, and a finger that only pushes holds the tilting face down by friction, so a block deeper
  than tall slides instead of tipping. With the TCP over the block it reaches the edge along the
  error axis and pushes with ``pos(err)@kp2`` holding the edge's height. With the single
  keypoint ``top_center_2`` (:class:`SingleKeypointBlockScript`) it descends to the top's height
  behind the block and pushes the near top edge (``force(x_obj)@kp0``): enough for blocks about
  as deep as tall.
* **door** (4 levels): turn the EE so that it points along the lever toward the spindle with
  the fingers opening vertically (``rot(z_ee->-y_obj)``, ``rot(y_ee->z_obj)``) while rising
  and lining up with the lever near its tip (``force(z_obj)@kp3``, ``force(y_obj)@kp3``);
  reach ``handle_top`` (``pos(err)@kp3``) with the gripper open; while the latch holds, turn
  the lever tip down with the open fingers around it (``curl(-x_obj)@kp0``), close, and pull
  (``force(-x_obj)`` with the curl still holding the lever down). Once the door is off the
  latch, a lost grip is re-taken on the lever at rest (the latch no longer matters) and the pull
  continues (``force(-x_obj)`` with the rotation controllers following the door).
  Shapes of the ``varied`` group that stop the fingers short (the plan of both door scripts,
  not the single-keypoint one): a reach pressing on a part in front of ``handle_top``'s plane
  (> 30 N: an L-shaped crank's drop under the lower finger) backs off, ducks 2.5 cm under
  ``handle_top`` (``force(-z_obj)``) and creeps in along the door normal (``force(x_obj)@kp3``,
  bounded force); a reach or pull in which the arm stops moving (the IK finds no solution for the
  step's translation and rotation together) creeps or pulls on without the rotation (``drag``);
  a lever lost before the latch lets go is taken again.
  ``two_level_plan`` sends the same phases at most two controllers a step
  (:class:`TwoLevelDoorScript`: orienting rotates first and lines up once the rotation is
  done; reaching, pulling and re-grasping keep only the pointing rotation) instead of cutting
  the four-controller steps into chunks sent round robin: what the door's behaviour clones copy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import tac_maniskill  # noqa: F401  (registers the tasks)
from tac_maniskill.controllers import tcp_pose_in_base
from tac_maniskill.tasks import REGISTRY, task
from tac_maniskill.wrapper import TACWrapper

TASK_OF_ENV = {env_id: t.task for env_id, t in REGISTRY.items()}


@dataclass
class ScriptConfig:
    """What a scripted rollout runs: the task, the split and how the plan is sent."""

    env_id: str = "TAC-ButtonPress-v1"
    """one of TAC-ButtonPress-v1, TAC-BlockTumble-v1, TAC-DoorOpen-v1"""
    split: str = "test"
    video_size: int = 512
    """video frame width and height, pixels"""
    handle_family: Optional[str] = None
    """door only: simple (default), complex, config_a, config_b, varied"""
    variation_group: Optional[str] = None
    """the task's variation group: button and block default (the default) or varied; the door's is
    its handle family (the same as handle_family)"""
    seed: int = 0
    hold_steps: int = 2
    max_episode_steps: Optional[int] = None
    """control-step limit (default: the paper's episode, the task's episode_policy_steps × hold_steps)"""
    max_levels: Optional[int] = None
    """compose at most this many controllers per policy step (default: the script's own levels);
    a longer plan is sent in chunks of this size on successive policy steps, round robin — what a
    policy with fewer priority levels would have to do"""
    controller_set: str = "keypoints+axes"
    """the wrapper's controller set: keypoints+axes, or manual (TAC Manual's hand-chosen
    controllers: whether they can carry the plan; a plan controller the set lacks is a
    ValueError naming it)"""
    single_keypoint: bool = False
    """door and block: the plan with the single keypoint of the policy that learned keypoints are
    evaluated with (door handle_top, block top_center_2) over that policy's controller set"""
    two_level_plan: bool = False
    """door only: the plan whose every step fits two priority levels (no round-robin chunks;
    :class:`TwoLevelDoorScript`, with single_keypoint and robust_plan
    :class:`TwoLevelRobustSingleKeypointDoorScript`), the one a memoryless policy can be cloned from"""
    robust_plan: bool = False
    """door, with single_keypoint: the single-keypoint plan that takes the lever wherever the
    hand stops on it and grasps again when it loses it (:class:`RobustSingleKeypointDoorScript`)"""


class _View:
    """What a script reads each policy step: TCP pose, keypoints and object axes in the robot
    base frame, plus the env's info."""

    def __init__(self, env: TACWrapper, info: dict):
        p, R = tcp_pose_in_base(env.unwrapped.agent)
        self.tcp = p[0]
        self.R = R[0]
        self.keypoints = env.targets.keypoints[0]
        self.axes = env.targets.object_axes[0].T.contiguous()  # x_obj, y_obj, z_obj as rows: base frame -> object coordinates
        self.contact = float(env.unwrapped.ee_contact_force()[0].norm())  # N
        self.gripper_speed = float(env.unwrapped.agent.robot.get_qvel()[0, -2:].sum().abs())  # m/s, how fast the finger gap changes
        self.gap = float(env.unwrapped.agent.robot.get_qpos()[0, -2:].sum())  # m, the finger gap
        self.controller_names = env.controllers.names
        self.info = info

    def rel(self, k: int) -> torch.Tensor:
        """TCP minus keypoint k, in object-axis coordinates (m)."""
        return self.axes @ (self.tcp - self.keypoints[k])

    def scalar(self, key: str) -> float:
        return float(self.info[key].reshape(-1)[0]) if key in self.info else 0.0


class Script:
    """A phase machine: ``act(view) -> tuple of controller names`` (top priority first)."""

    levels = 1

    def reset(self) -> None:
        self.phase = self.first
        self.in_phase = 0

    def _goto(self, phase: str) -> None:
        if phase != self.phase:
            self.phase, self.in_phase = phase, 0

    def act(self, v: _View) -> tuple[str, ...]:
        prev = self.phase
        self.transition(v)
        if self.phase == prev:
            self.in_phase += 1
        return self.controllers(v)

    def transition(self, v: _View) -> None:
        raise NotImplementedError

    def controllers(self, v: _View) -> tuple[str, ...]:
        raise NotImplementedError


class ButtonScript(Script):
    levels = 2
    first = "align"

    def transition(self, v):
        if self.phase == "align" and v.rel(0)[:2].norm() < 0.004:
            self._goto("press")

    def controllers(self, v):
        if self.phase == "align":
            return ("pos(x_obj)@kp0", "pos(y_obj)@kp0")
        return ("force(-z_obj)", "pos(err)@kp0")


class BlockScript(Script):
    levels = 2
    first = "start"
    EDGE, CENTRE = 2, 7  # near_edge_2, top_center_2
    BEHIND = -0.012  # the fingers clear the near face when the TCP is this far behind it (m)
    TOUCH = 1.0  # N: the finger is on the near face

    def transition(self, v):
        r = v.rel(self.EDGE)
        if self.phase == "start":
            self._goto("descend" if r[0] < self.BEHIND else "reach")
        elif self.phase == "descend" and abs(r[2]) < 0.005 and abs(r[1]) < 0.01:
            self._goto("push")
        elif self.phase == "push" and v.contact > self.TOUCH:
            self._goto("lift_push")
        elif self.phase == "reach" and r.norm() < 0.015:
            self._goto("push_held")

    def controllers(self, v):
        e, c = self.EDGE, self.CENTRE
        return {
            "descend": (f"force(z_obj)@kp{e}", f"force(y_obj)@kp{e}"),
            "reach": (f"pos(err)@kp{e}", "none"),
            "push": (f"force(x_obj)@kp{c}", "none"),
            "lift_push": (f"force(x_obj)@kp{c}", f"force(z_obj)@kp{c}"),
            "push_held": (f"force(x_obj)@kp{c}", f"pos(err)@kp{e}"),
        }[self.phase]


class ManualBlockScript(BlockScript):
    """The block plan through TAC (Manual)'s block set, which lines up sideways with a position
    attractor (``pos(y_obj)@kp2``) instead of a force controller."""

    def controllers(self, v):
        names = super().controllers(v)
        return tuple(f"pos(y_obj)@kp{self.EDGE}" if n == f"force(y_obj)@kp{self.EDGE}" else n for n in names)


class SingleKeypointBlockScript(Script):
    """The block plan with one keypoint (``top_center_2``, kp0 of its provider, the single-keypoint
    policy's): from behind the block, descend to the top's height lined up with the keypoint
    (``force(z_obj)@kp0``, ``force(y_obj)@kp0``), then push toward the top centre
    (``force(x_obj)@kp0``), so the finger pushes the near top edge. With no keypoint on the near
    face it cannot push lower and rise (:class:`BlockScript`): it tumbles every block less than
    1.08 times as deep as tall (35 of the 36 training blocks at least 13.5 cm tall among them) and
    lets most deeper ones slide; those the PPO policy tumbles by pressing on the top and dragging
    it (``docs/experiments.md``)."""

    levels = 2
    first = "descend"
    LINED_UP = (0.005, 0.01)  # m: |height| and |sideways| offsets from the keypoint that end the descent

    def transition(self, v):
        r = v.rel(0)
        if self.phase == "descend" and abs(r[2]) < self.LINED_UP[0] and abs(r[1]) < self.LINED_UP[1]:
            self._goto("push")

    def controllers(self, v):
        return {"descend": ("force(z_obj)@kp0", "force(y_obj)@kp0"), "push": ("force(x_obj)@kp0",)}[self.phase]


class DoorScript(Script):
    levels = 4
    first = "orient"
    ROT = ("rot(z_ee->-y_obj)", "rot(y_ee->z_obj)")
    GRASP = 3  # handle_top (near the lever's tip)
    TURN = "curl(-x_obj)@kp0"  # about the spindle through handle_root
    TURNED = 1.3  # rad, past the latch's 1.22
    LATCH = 0.02  # rad, door angle below which the latch can catch
    ROT_DONE = 0.1  # rad, rotation error (pointing + fingers) under which orienting is done
    # Reaching the lever, for shapes whose parts stop the fingers short of handle_top (a crank's
    # drop, a paddle on a back plate) or poses where the arm stops moving:
    ROBUST_REACH = True  #: False: the reach of the plan before these (SingleKeypointDoorScript keeps it)
    BLOCKED = 30.0  # N: reaching, the fingers press on a part in front of handle_top's plane (a crank's drop) ...
    BLOCKED_NEAR = 0.03  # m: ... within this of handle_top: back off, duck under the part and creep in (pressing on
    # shoves the lever down, and an unlatched door shut)
    DUCK_UNDER = True  #: False: contact while reaching never starts backing off and ducking (no part to duck under)
    BACK_STEPS = 2  # policy steps of backing off before ducking
    DUCK = 0.025  # m: the TCP ducks this far under handle_top (the lower finger passes under a crank's drop)
    DUCK_STEPS = 10  # at most this many policy steps of ducking
    STALL_MOVE = 0.002  # m: the TCP moved less than this over the last two policy steps while reaching or pulling:
    # stalled (seen with a rotation controller in the step: the arm's IK finds no joint solution for the combined
    # translation and rotation, and the arm holds still every step), so the fallbacks drop the rotation
    CREEP_STEPS = 10  # policy steps of creeping after which a TCP within BLOCKED_NEAR of handle_top takes the lever from there
    AT_PLANE = 0.006  # m: creeping ends with the TCP this close to handle_top's plane (normal to the door)
    DOOR_PUSHED = 0.03  # rad: off the latch, a reach or creep that closed the door this much since it began is
    # pressing on the lever (an unlatched door gives way before the contact force builds up)

    def reset(self) -> None:
        super().reset()
        self.tcp_history: list[torch.Tensor] = []
        self.gap_history: list[float] = []
        self.phase_door = 0.0  # door angle when the current phase began

    def act(self, v: _View) -> tuple[str, ...]:
        self.tcp_history = self.tcp_history[-2:] + [v.tcp.clone()]
        self.gap_history = self.gap_history[-1:] + [v.gap]
        names = super().act(v)
        if self.in_phase == 0:
            self.phase_door = v.scalar("door_angle")
        return names

    def _pushing_door(self, v: _View) -> bool:
        """Off the latch: the door closed by DOOR_PUSHED since this phase began."""
        door = v.scalar("door_angle")
        return door >= self.LATCH and door < self.phase_door - self.DOOR_PUSHED

    def _stalled(self) -> bool:
        h = self.tcp_history
        return self.in_phase >= 3 and len(h) == 3 and float((h[-1] - h[0]).norm()) < self.STALL_MOVE

    def _creep(self, v: _View) -> Optional[str]:
        """The controller that creeps onto handle_top's plane along the door normal with a bounded
        force (1.2 cm a step in free space, where the position attractor's 2.4 cm steps can leave
        the arm's IK without a solution), or None when the set has none."""
        name = f"force(x_obj)@kp{self.GRASP}"
        return name if name in v.controller_names else None

    def _reached(self, v: _View, r: torch.Tensor) -> bool:
        """Reaching is done: the TCP is at handle_top, or as close as the lever lets it."""
        return bool(r.norm() < 0.006 or (r.norm() < 0.015 and self.in_phase >= 8))

    def _rot_error(self, v: _View) -> float:
        pointing = torch.arccos((-v.R[:, 2] @ v.axes[1]).clamp(-1, 1))
        fingers = torch.arccos((v.R[:, 1] @ v.axes[2]).clamp(-1, 1))
        return float(pointing + fingers)

    def transition(self, v):
        r = v.rel(self.GRASP)
        latched = v.scalar("door_angle") < self.LATCH
        handle = v.scalar("handle_angle")
        lined_up = abs(r[1]) < 0.01 and abs(r[2]) < 0.005
        p = self.phase
        if p == "orient" and self._rot_error(v) < self.ROT_DONE and lined_up:
            self._goto("reach")
        elif p == "reach" and self._reached(v, r):
            self._goto("turn" if latched else "close")
        elif p == "reach" and self.ROBUST_REACH and self.DUCK_UNDER and self._creep(v) is not None and r[0] < -self.AT_PLANE and (
                (v.contact > self.BLOCKED and r.norm() < self.BLOCKED_NEAR) or self._pushing_door(v)):
            self._goto("back")
        elif p == "reach" and self.ROBUST_REACH and self._stalled() and self._creep(v) is not None:
            self._goto("creep")
        elif p == "back" and self.in_phase >= self.BACK_STEPS:
            self._goto("duck")
        elif p == "duck" and (r[2] < -self.DUCK or self.in_phase >= self.DUCK_STEPS):
            self._goto("creep")
        elif p == "creep" and (abs(r[0]) < self.AT_PLANE or (self.in_phase >= self.CREEP_STEPS and r.norm() < self.BLOCKED_NEAR)
                               or (self.in_phase >= 2 and v.contact > self.BLOCKED) or self._pushing_door(v)):
            self._goto("turn" if latched else "close")
        elif p == "turn" and handle > self.TURNED:
            self._goto("close")
        elif p == "close" and self.in_phase >= 3:
            self._goto("pull" if latched else "pull_free")
        elif (p == "pull" and handle < 0.9 and (self.ROBUST_REACH or not latched)) or (p in ("pull_free", "drag") and r.norm() > 0.02):
            self._goto("reopen")  # lost the lever: take it again
        elif p == "pull_free" and self.ROBUST_REACH and self._stalled():
            self._goto("drag")  # pull on without turning the hand
        elif p == "reopen" and self.in_phase >= 2:
            self._goto("realign")
        elif p == "realign" and lined_up:
            self._goto("reach")

    def controllers(self, v):
        g, turn, rot = self.GRASP, self.TURN, self.ROT
        latched = v.scalar("door_angle") < self.LATCH
        return {
            "orient": rot + (f"force(z_obj)@kp{g}", f"force(y_obj)@kp{g}"),
            "reach": (f"pos(err)@kp{g}",) + rot,
            "back": ("force(-x_obj)",) + rot,
            "duck": ("force(-z_obj)",) + rot,
            "creep": (self._creep(v), f"force(y_obj)@kp{g}"),
            "drag": ("force(-x_obj)",),
            "turn": (turn,),
            "close": ("gripper(close)", turn) if latched else ("gripper(close)",) + rot,
            "pull": ("force(-x_obj)", turn),
            "pull_free": ("force(-x_obj)",) + rot,
            "reopen": ("gripper(open)",) + rot,
            "realign": rot + (f"force(z_obj)@kp{g}", f"force(y_obj)@kp{g}"),
        }[self.phase]


class TwoLevelDoorScript(DoorScript):
    """The door plan with at most two controllers a step, so no phase is sent in round-robin
    chunks: a memoryless policy cloned from it (``pretrain_bc --two-level-plan``) sees in the
    state which chunk comes next. Orienting turns the EE first (the two rotations) and lines up
    (the two forces) once the rotation error is under :attr:`ROT_DONE`; reaching, pulling and
    re-grasping keep only the pointing rotation ``rot(z_ee->-y_obj)`` (the EE is already
    oriented; the pd_ee_delta_pose target holds the rest of its orientation). Off the latch,
    closing ends when the fingers stop rather than after a count of steps (their speed, or a gap
    that stopped changing, or fingers pressing on the lever), and the varied shapes' fallbacks
    (back, duck, creep, drag: :class:`DoorScript`) send two controllers too."""

    levels = 2
    FINGERS_STILL = 0.05  # m/s: the fingers have closed on the lever
    GAP_STILL = 0.001  # m: ... or the finger gap changed less than this over the last policy step
    GRIPPED = 10.0  # N: ... or the fingers press on the lever this hard (a steep lever section slips out of
    # fingers that keep closing; pulling at once keeps the part of the grip that holds)

    def transition(self, v):
        # Off the latch, closing ends once the fingers stop (the policy sees their speed), not
        # after a count of steps: the count's last step looks like the pull's first, and a
        # greedy clone that keeps closing a closed gripper stands still for the rest of the episode.
        # The simulator can report a finger speed of ~1 m/s on fingers pressed still against a
        # lever (seen on curved levers and knobs), so a gap that stopped changing ends it too.
        if self.phase == "close" and v.scalar("door_angle") >= self.LATCH:
            stopped = self.ROBUST_REACH and ((self.in_phase >= 2 and abs(self.gap_history[-1] - self.gap_history[0]) < self.GAP_STILL)
                                             or v.contact > self.GRIPPED)
            if self.in_phase >= 1 and (v.gripper_speed < self.FINGERS_STILL or stopped):
                self._goto("pull_free")
            return
        super().transition(v)

    def controllers(self, v):
        g, turn, (point, fingers) = self.GRASP, self.TURN, self.ROT
        if self.phase in ("orient", "realign"):
            if self._rot_error(v) >= self.ROT_DONE:
                return (point, fingers)
            return (f"force(z_obj)@kp{g}", f"force(y_obj)@kp{g}")
        latched = v.scalar("door_angle") < self.LATCH
        return {
            "reach": (f"pos(err)@kp{g}", point),
            "back": ("force(-x_obj)", point),
            "duck": ("force(-z_obj)", point),
            "creep": (self._creep(v), f"force(y_obj)@kp{g}"),
            "drag": ("force(-x_obj)", "none"),
            "turn": (turn,),
            "close": ("gripper(close)", turn if latched else point),
            "pull": ("force(-x_obj)", turn),
            "pull_free": ("force(-x_obj)", point),
            "reopen": ("gripper(open)", point),
        }[self.phase]


class SingleKeypointDoorScript(DoorScript):
    """The door plan with one keypoint (``handle_top``, kp0 of its provider): the turn circles
    the handle frame's origin (``curl(-x_obj)``, the spindle) instead of ``handle_root``."""

    GRASP = 0
    TURN = "curl(-x_obj)"
    ROBUST_REACH = False  # the plan the single-keypoint policies were cloned from, unchanged


class RobustSingleKeypointDoorScript(SingleKeypointDoorScript):
    """The single-keypoint plan for levers of any length and standoff, with a keypoint anywhere
    on the lever (``jittered:handle_top``). Three changes to :class:`SingleKeypointDoorScript`,
    each from a failure seen on config_a paddles with the jittered point:

    - reaching ends where the hand stops on the lever: lined up with the point across the lever
      (< 1 cm normal to the door and vertically) but up to 4 cm along it, since a finger
      touching the paddle can push the hand along the lever and hold it there, and any grasp
      along the lever turns it about the spindle; the "as close as the lever lets it" end
      (within 1.5 cm) also needs the TCP within 4 mm of the point's plane, since fingers that
      stop short of the paddle's far face push the lever down instead of closing round it;
    - a lever lost while turning or pulling is grasped again, and a stalled free pull drags on
      (:attr:`DoorScript.ROBUST_REACH`; the earlier plan pulled at the air until time ran out);
    - contact while reaching never backs off and ducks (:attr:`DoorScript.DUCK_UNDER`): a
      paddle has no drop to duck under, and the fingers touch it on the way to every grasp.

    With the jittered point, over 600 three-family train episodes (``pretrain_bc
    --single-keypoint --robust-plan``, ``plan_success_per_family``), it opens simple 0.990 /
    config_a 0.735 / config_b 0.715 of its doors, against 0.885 / 0.500 / 0.510 for the earlier
    plan (``docs/experiments.md``)."""

    ROBUST_REACH = True
    DUCK_UNDER = False
    AT_POINT_PLANE = 0.004  # m: the "as close as it lets" end needs the TCP this near the point's plane (door normal)
    ON_LEVER = 0.04  # m: a stopped hand this near the point along the lever has reached it ...
    ACROSS = 0.01  # m: ... when it is this near it normal to the door and vertically

    def _reached(self, v: _View, r: torch.Tensor) -> bool:
        if r.norm() < 0.006:
            return True
        if self.in_phase < 8:
            return False
        if self._stalled() and abs(r[0]) < self.ACROSS and abs(r[2]) < self.ACROSS and r.norm() < self.ON_LEVER:
            return True
        return bool(r.norm() < 0.015 and abs(r[0]) < self.AT_POINT_PLANE)


class TwoLevelRobustSingleKeypointDoorScript(TwoLevelDoorScript, RobustSingleKeypointDoorScript):
    """:class:`RobustSingleKeypointDoorScript` sent two controllers a step (:class:`TwoLevelDoorScript`'s
    phases): the plan a memoryless single-keypoint policy is cloned from. Sent over two levels,
    the robust plan's three-controller reach goes out in round-robin chunks ((attractor,
    pointing), (fingers, none)) whose next one the state cannot show while the arm stands still:
    a clone of it was seen repeating one chunk in front of a paddle until time ran out. Here
    the reach keeps only the pointing rotation, and creeping also ends where the hand has
    stopped near the point (:meth:`DoorScript._stalled`, which the arm's joint speeds in the
    observation show), not only after :attr:`DoorScript.CREEP_STEPS` counted steps."""

    def transition(self, v):
        if self.phase == "creep" and self._stalled() and v.rel(self.GRASP).norm() < self.BLOCKED_NEAR:
            self._goto("turn" if v.scalar("door_angle") < self.LATCH else "close")
            return
        super().transition(v)


CONTROLLER_SETS = ("keypoints+axes", "manual")
SCRIPTS = {"button_press": ButtonScript, "block_tumble": BlockScript, "door_open": DoorScript}
MANUAL_SCRIPTS = {"block_tumble": ManualBlockScript}  # tasks whose plan needs other names in the manual set
SINGLE_KEYPOINT = {"door_open": (SingleKeypointDoorScript, "ground_truth:handle_top"),
                   "block_tumble": (SingleKeypointBlockScript, "ground_truth:top_center_2")}
ROBUST_SINGLE_KEYPOINT = {"door_open": RobustSingleKeypointDoorScript}
TWO_LEVEL_ROBUST_SINGLE_KEYPOINT = {"door_open": TwoLevelRobustSingleKeypointDoorScript}
TWO_LEVEL_SCRIPTS = {"door_open": TwoLevelDoorScript}  # tasks whose own plan needs more than two levels


def make_env(args: ScriptConfig, variation: int, render: bool) -> TACWrapper:
    kwargs = dict(obs_mode="state", split=args.split, variation=variation)
    group = variation_group(args)
    if group is not None:
        kwargs["handle_family" if TASK_OF_ENV[args.env_id] == "door_open" else "variation_group"] = group
    # the paper's episode: 120 policy steps (door 240), as in training
    kwargs["max_episode_steps"] = args.max_episode_steps or task(args.env_id).episode_policy_steps * args.hold_steps
    if render:
        kwargs["render_mode"] = "rgb_array"
        kwargs["human_render_camera_configs"] = dict(width=args.video_size, height=args.video_size)
    env = gym.make(args.env_id, **kwargs)
    script, keypoints = script_for(args)
    levels = args.max_levels or script.levels
    return TACWrapper(env, args.controller_set, keypoints, priority_levels=levels, hold_steps=args.hold_steps)


def script_for(args: ScriptConfig) -> tuple[type, str]:
    """The script class for ``args`` and the keypoint provider it plans with."""
    task = TASK_OF_ENV[args.env_id]
    if args.two_level_plan:
        if task not in TWO_LEVEL_SCRIPTS:
            raise ValueError(f"--two-level-plan: allowed only for {[e for e, t in TASK_OF_ENV.items() if t in TWO_LEVEL_SCRIPTS]} "
                             f"(the other plans fit two levels already), not {args.env_id}")
        if args.single_keypoint and args.robust_plan and args.controller_set == "keypoints+axes":
            return TWO_LEVEL_ROBUST_SINGLE_KEYPOINT[task], SINGLE_KEYPOINT[task][1]
        if args.single_keypoint or args.controller_set != "keypoints+axes":
            raise ValueError("--two-level-plan: the 4-keypoint plan, or with --single-keypoint the robust one (--robust-plan), over "
                             f"the keypoints+axes set (got --single-keypoint {args.single_keypoint}, --robust-plan {args.robust_plan}, "
                             f"--controller-set {args.controller_set!r})")
        return TWO_LEVEL_SCRIPTS[task], "ground_truth"
    if args.robust_plan and not args.single_keypoint:
        raise ValueError("--robust-plan: the door's single-keypoint plan only; add --single-keypoint")
    if args.single_keypoint:
        if task not in SINGLE_KEYPOINT:
            raise ValueError(f"--single-keypoint: allowed only for {[e for e, t in TASK_OF_ENV.items() if t in SINGLE_KEYPOINT]}, not {args.env_id}")
        script, keypoints = SINGLE_KEYPOINT[task]
        if args.robust_plan and task not in ROBUST_SINGLE_KEYPOINT:
            raise ValueError(f"--robust-plan: allowed only for {[e for e, t in TASK_OF_ENV.items() if t in ROBUST_SINGLE_KEYPOINT]}, not {args.env_id}")
        return (ROBUST_SINGLE_KEYPOINT[task] if args.robust_plan else script), keypoints
    if args.controller_set == "manual" and task in MANUAL_SCRIPTS:
        return MANUAL_SCRIPTS[task], "ground_truth"
    return SCRIPTS[task], "ground_truth"


def chunk_plan(names: tuple[str, ...], levels: int, step: int) -> tuple[str, ...]:
    """The ``step``-th chunk (round robin) of a plan cut into pieces of at most ``levels``."""
    chunks = [names[i:i + levels] for i in range(0, len(names), levels)] or [()]
    return chunks[step % len(chunks)]


def run_episode(env: TACWrapper, script: Script, seed: int, video: Optional[Path] = None,
                record: Optional[list] = None, actor: Optional[Callable] = None) -> dict:
    """One closed-loop episode; returns success, policy and control steps, last phase. The
    script's plan is cut to the wrapper's priority levels (:func:`chunk_plan`). ``record``: a
    list that gets one ``(observation, the script's action indices, reward)`` per policy step
    (the wrapper's batched observation; demonstrations for behaviour cloning). ``actor``:
    ``actor(observation) -> action indices`` is executed instead of the script's choice, which
    then only labels the step (DAgger); the script's phases still follow the state."""
    obs, info = env.reset(seed=seed)
    script.reset()
    frames = []
    steps, success = 0, False
    while True:
        if video is not None:
            frames.append(_frame(env))
        levels = env.priority_levels
        names = chunk_plan(tuple(script.act(_View(env, info))), levels, steps)
        names = names + ("none",) * (levels - len(names))
        action = env.controllers.indices(names)
        next_obs, reward, terminated, truncated, info = env.step(action if actor is None else actor(obs))
        if record is not None:
            record.append((obs, action, float(reward.reshape(-1)[0])))
        obs = next_obs
        steps += 1
        success = bool(info["success"].reshape(-1)[0])
        if bool(terminated.reshape(-1)[0]) or bool(truncated.reshape(-1)[0]):
            break
    if video is not None:
        frames.append(_frame(env))
        import imageio

        video.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(video, frames, fps=10, macro_block_size=1)
    return {
        "success": success,
        "steps": steps,
        "control_steps": int(env.unwrapped.elapsed_steps.reshape(-1)[0]),
        "last_phase": script.phase,
    }


def _frame(env) -> np.ndarray:
    img = env.render()
    img = img.cpu().numpy() if isinstance(img, torch.Tensor) else np.asarray(img)
    return img[0] if img.ndim == 4 else img


def variation_group(args: ScriptConfig) -> Optional[str]:
    """The variation group ``args`` names (None: the task's default); ValueError for an unknown
    one, naming the allowed groups."""
    from tac_maniskill.assets.variations import TASK_GROUPS

    t = TASK_OF_ENV[args.env_id]
    group = args.variation_group
    if args.handle_family is not None:
        if t != "door_open":
            raise ValueError(f"--handle-family {args.handle_family!r} is for TAC-DoorOpen-v1, not {args.env_id}: "
                             f"pass --variation-group (allowed {list(TASK_GROUPS[t])})")
        if group is not None and group != args.handle_family:
            raise ValueError(f"--handle-family {args.handle_family!r} and --variation-group {group!r} name different groups; give one")
        group = args.handle_family
    if group is not None and group not in TASK_GROUPS[t]:
        raise ValueError(f"variation group {group!r} for {args.env_id}: allowed {list(TASK_GROUPS[t])}")
    return group


def check_config(args: ScriptConfig) -> None:
    """ValueError naming the field for a config no script can run."""
    if args.env_id not in TASK_OF_ENV:
        raise ValueError(f"--env-id {args.env_id!r}: allowed {list(TASK_OF_ENV)}")
    variation_group(args)
    if args.max_levels is not None and args.max_levels < 1:
        raise ValueError(f"--max-levels {args.max_levels}: allowed None or an integer >= 1")
    if args.controller_set not in CONTROLLER_SETS:
        raise ValueError(f"--controller-set {args.controller_set!r}: allowed {list(CONTROLLER_SETS)}")
    if args.single_keypoint and args.controller_set != "keypoints+axes":
        raise ValueError(f"--single-keypoint plans over the keypoints+axes set, not --controller-set {args.controller_set!r}")


def solve(args: ScriptConfig, variations: Optional[list[int]] = None, video_dir: Optional[Path] = None) -> dict:
    """One scripted episode per variation of ``args.split`` (default: the whole split), one MP4
    each into ``video_dir`` if given: ``env_id``, the settings, ``success_rate``, ``solved`` and
    per-variation ``results`` (variation, success, policy steps, control steps, last phase)."""
    check_config(args)
    script_cls, keypoints = script_for(args)
    probe = make_env(args, 0, render=False)
    n_var = len(probe.unwrapped.specs)
    probe.close()
    variations = list(range(n_var)) if variations is None else list(variations)
    bad = [v for v in variations if not 0 <= v < n_var]
    if bad:
        raise ValueError(f"--variations {bad}: allowed 0..{n_var - 1} for the {args.split} split")
    script = script_cls()
    results = []
    t0 = time.time()
    for v in tqdm(variations, desc=args.env_id):
        env = make_env(args, v, render=video_dir is not None)
        video = None if video_dir is None else video_dir / f"{args.env_id}_{args.split}_{v:02d}.mp4"
        r = run_episode(env, script, seed=args.seed + v, video=video)
        env.close()
        results.append({"variation": v, **r, **({"video": str(video)} if video else {})})
    solved = sum(r["success"] for r in results)
    return {
        "env_id": args.env_id,
        "split": args.split,
        "handle_family": args.handle_family,
        "variation_group": variation_group(args) or task(args.env_id).default_group,
        "controllers": args.controller_set,
        "keypoints": keypoints,
        "num_controllers": len(probe.controllers),
        "priority_levels": args.max_levels or script.levels,
        "hold_steps": args.hold_steps,
        "success_rate": solved / len(results) if results else 0.0,
        "solved": solved,
        "num_variations": len(results),
        "results": results,
        "wall_s": round(time.time() - t0, 1),
    }
