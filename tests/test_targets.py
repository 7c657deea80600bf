"""TargetSource without an env step: a stand-in task whose object is moved by hand; the provider
schedules, tracking of reset-time targets, partial resets, the robot base frame and the
defaults TACWrapper gets from ``TargetSource.for_controllers``."""

import math
from types import SimpleNamespace

import pytest
import torch
from mani_skill.utils.structs import Pose

from tac_maniskill.controllers import RobotFrame, candidate_axes, controller_set, keypoints_axes_set, tcp_pose_in_base
from tac_maniskill.keypoints.provider import GroundTruthKeypoints
from tac_maniskill.targets import TargetSource, check_keypoints

ROOT = torch.tensor([-0.615, 0.0, 0.0])  # the robot base in the world, as in the TAC tasks


def _rot_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _Task:
    """``num_envs`` objects, each with a pose (R, t) in the world and two keypoints fixed on it."""

    def __init__(self, num_envs=2, tracking=True):
        self.num_envs = num_envs
        root = Pose.create_from_pq(p=ROOT.repeat(num_envs, 1))
        tcp = Pose.create_from_pq(p=torch.tensor([[0.1, 0.0, 0.3]]).repeat(num_envs, 1), q=torch.tensor([[0.0, 1.0, 0.0, 0.0]]).repeat(num_envs, 1))
        self.agent = SimpleNamespace(robot=SimpleNamespace(root=SimpleNamespace(pose=root)), tcp=SimpleNamespace(pose=tcp))
        self.local = torch.tensor([[0.05, 0.0, 0.1], [0.0, 0.05, 0.1]])  # object frame, m
        self.R = torch.eye(3).repeat(num_envs, 1, 1)
        self.t = torch.tensor([0.1, 0.0, 0.0]).repeat(num_envs, 1)
        if not tracking:
            self.object_pose_matrix = None

    def move(self, env: int, angle: float, shift) -> None:
        self.R[env] = _rot_z(angle)
        self.t[env] = self.t[env] + torch.tensor(shift)

    def semantic_keypoints(self):
        return self.local @ self.R.transpose(1, 2) + self.t.unsqueeze(1)

    def object_axes(self):
        return self.R.clone()

    def object_pose_matrix(self):
        T = torch.eye(4).repeat(self.num_envs, 1, 1)
        T[:, :3, :3], T[:, :3, 3] = self.R, self.t
        return T


class _Counting:
    """A provider that counts its calls and declares a refresh schedule."""

    def __init__(self, refresh="reset"):
        self.refresh, self.calls = refresh, 0

    def __call__(self, env, obs=None):
        self.calls += 1
        return env.semantic_keypoints()


def test_reset_reads_keypoints_and_axes_into_the_base_frame_as_columns():
    task = _Task()
    task.move(1, math.pi / 2, [0.0, 0.1, 0.0])
    src = TargetSource(task, GroundTruthKeypoints())
    assert not src.ready
    with pytest.raises(RuntimeError, match="reset"):
        src.targets  # noqa: B018
    t = src.reset(obs=None)
    assert src.ready and t is src.targets
    torch.testing.assert_close(t.keypoints, task.semantic_keypoints() - ROOT)  # base frame: a translation here
    assert t.axes.shape == (2, 3, 6)
    torch.testing.assert_close(t.axes[:, :, :3], torch.eye(3).expand(2, 3, 3))  # world axes
    torch.testing.assert_close(t.object_axes, task.object_axes())  # object axes as columns, as the env's
    torch.testing.assert_close(t.axes[1, :, 3], torch.tensor([0.0, 1.0, 0.0]), atol=1e-6, rtol=0)  # x_obj turned onto y
    assert t.origin is None


@pytest.mark.parametrize("refresh, per_control, per_policy", [("reset", 0, 0), ("policy_step", 0, 1), ("control_step", 1, 1)])
def test_the_provider_is_read_on_its_schedule(refresh, per_control, per_policy):
    task = _Task()
    provider = _Counting(refresh)
    src = TargetSource(task, provider, keypoint_refresh=refresh)
    src.reset(None)
    assert provider.calls == 1
    src.after_control_step(None)
    assert provider.calls == 1 + per_control
    src.after_policy_step(None)
    assert provider.calls == 1 + per_control + per_policy
    task.move(0, 0.3, [0.02, 0.0, 0.0])
    src.after_policy_step(None)
    moved = src.targets.keypoints[0]
    if refresh == "reset":  # not read again, not tracked: the targets stay where they were found
        torch.testing.assert_close(moved, task.local + torch.tensor([0.1, 0.0, 0.0]) - ROOT)
    else:
        torch.testing.assert_close(moved, task.semantic_keypoints()[0] - ROOT)


@pytest.mark.parametrize("track", ["policy_step", "control_step"])
def test_reset_time_targets_follow_the_object_when_tracking(track):
    task = _Task()
    provider = _Counting()
    src = TargetSource(task, provider, keypoint_refresh="reset", track_refresh=track)
    src.reset(None)
    task.move(0, math.pi / 3, [0.0, 0.05, 0.02])
    src.after_control_step(None)
    if track == "control_step":
        torch.testing.assert_close(src.targets.keypoints, task.semantic_keypoints() - ROOT)
    else:  # only after the policy step
        assert not torch.allclose(src.targets.keypoints, task.semantic_keypoints() - ROOT)
    src.after_policy_step(None)
    assert provider.calls == 1  # the provider was not read again: the object's pose moved the points
    torch.testing.assert_close(src.targets.keypoints, task.semantic_keypoints() - ROOT)
    torch.testing.assert_close(src.targets.object_axes, task.object_axes())
    assert TargetSource(task, provider, track_refresh="reset").track_refresh is None  # tracking "at reset" is no tracking


def test_a_partial_reset_reads_only_its_rows():
    task = _Task(num_envs=3)
    src = TargetSource(task, GroundTruthKeypoints(), keypoint_refresh="reset", track_refresh="policy_step", needs_origin=True)
    src.reset(None)
    before = src.targets.keypoints.clone()
    for env in range(3):
        task.move(env, 0.5, [0.0, 0.0, 0.1])
    src.reset(None, rows=torch.tensor([1]))
    kp = src.targets.keypoints
    torch.testing.assert_close(kp[1], task.semantic_keypoints()[1] - ROOT)
    torch.testing.assert_close(kp[[0, 2]], before[[0, 2]])
    torch.testing.assert_close(src.targets.origin[1], task.t[1] - ROOT)  # the object origin, read with its row
    torch.testing.assert_close(src.targets.origin[[0, 2]], torch.tensor([0.1, 0.0, 0.0]) - ROOT.expand(2, 3))
    src.after_policy_step(None)  # envs 0 and 2 follow their (moved) objects, env 1 stays attached where it was read
    torch.testing.assert_close(src.targets.keypoints, task.semantic_keypoints() - ROOT)
    torch.testing.assert_close(src.targets.origin, task.t - ROOT)


def test_for_controllers_picks_the_tasks_defaults_and_checks():
    task = _Task()
    door = keypoints_axes_set("door_open", num_keypoints=2)  # the door refreshes after every policy step
    gt = TargetSource.for_controllers(task, "ground_truth", GroundTruthKeypoints(), door, 2)
    assert gt.keypoint_refresh == "policy_step" and gt.track_refresh is None
    once = _Counting()  # a plain provider: reset only, so its points are tracked
    tracked = TargetSource.for_controllers(task, once, once, door, 2)
    assert tracked.keypoint_refresh == "reset" and tracked.track_refresh == "policy_step"
    assert TargetSource.for_controllers(task, once, once, door, 2, track_object=False).track_refresh is None
    assert TargetSource.for_controllers(task, once, once, door, 2, keypoint_refresh="control_step").track_refresh is None
    untrackable = _Task(tracking=False)
    assert TargetSource.for_controllers(untrackable, once, once, door, 2).track_refresh is None
    with pytest.raises(ValueError, match="track_object=True needs env.object_pose_matrix"):
        TargetSource.for_controllers(untrackable, once, once, door, 2, track_object=True)
    single = keypoints_axes_set("door_open", num_keypoints=1)  # keypoint-free curls: the object origin
    assert TargetSource.for_controllers(task, "ground_truth", GroundTruthKeypoints(), single, 1).needs_origin
    with pytest.raises(ValueError, match="curl attractors need env.object_pose_matrix"):
        TargetSource.for_controllers(untrackable, "ground_truth", GroundTruthKeypoints(), single, 1)
    manual = controller_set("manual", "button_press")
    with pytest.raises(ValueError, match="targets the ground-truth semantic points"):
        TargetSource.for_controllers(task, once, once, manual, 2)
    selected = GroundTruthKeypoints(["button_center"])
    src = TargetSource.for_controllers(task, selected, selected, manual, 2)
    assert isinstance(src.provider, GroundTruthKeypoints) and src.provider.select is None  # manual: all the semantic points
    with pytest.raises(ValueError, match="returns 1 keypoints; the manual set needs 2"):
        TargetSource.for_controllers(task, "ground_truth", GroundTruthKeypoints(), manual, 1)
    with pytest.raises(ValueError, match="keypoint_refresh='sometimes'"):
        TargetSource(task, once, keypoint_refresh="sometimes")


def test_check_keypoints_names_what_was_expected():
    kp = torch.zeros(2, 3, 3)
    assert check_keypoints(kp, "p", 2) is kp
    for bad in (torch.zeros(1, 3, 3), torch.zeros(2, 3), torch.zeros(2, 0, 3), [[0.0, 0.0, 0.0]]):
        with pytest.raises(ValueError, match=r"expected a torch tensor \(num_envs=2, K, 3\)"):
            check_keypoints(bad, "p", 2)


def test_robot_frame_with_a_turned_base():
    """A base turned by 90 degrees about z and shifted: world points, vectors and column axes in
    its frame, and the TCP pose through the one helper."""
    from mani_skill.utils.geometry.rotation_conversions import matrix_to_quaternion

    R = _rot_z(math.pi / 2)
    root = Pose.create_from_pq(p=torch.tensor([[1.0, 2.0, 0.0]]), q=matrix_to_quaternion(R)[None])
    tcp = Pose.create_from_pq(p=torch.tensor([[1.0, 3.0, 0.5]]), q=matrix_to_quaternion(R)[None])
    agent = SimpleNamespace(robot=SimpleNamespace(root=SimpleNamespace(pose=root)), tcp=SimpleNamespace(pose=tcp))
    frame = RobotFrame(agent)
    assert not frame.identity
    torch.testing.assert_close(frame.points(torch.tensor([[1.0, 3.0, 0.5]])), torch.tensor([[1.0, 0.0, 0.5]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(frame.points(torch.tensor([[[2.0, 2.0, 0.0]]])), torch.tensor([[[0.0, -1.0, 0.0]]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(frame.vectors(torch.tensor([[0.0, 1.0, 0.0]])), torch.tensor([[1.0, 0.0, 0.0]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(frame.matrices(R[None]), torch.eye(3)[None], atol=1e-6, rtol=0)  # columns: the base's own axes
    p, R_tcp = tcp_pose_in_base(agent)
    torch.testing.assert_close(p, torch.tensor([[1.0, 0.0, 0.5]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(R_tcp, torch.eye(3)[None], atol=1e-6, rtol=0)
    state = frame.ee_state(SimpleNamespace(ee_contact_force=lambda: torch.tensor([[0.0, 2.0, 0.0]])), rotation=True, force=True)
    torch.testing.assert_close(state.position, p)
    torch.testing.assert_close(state.force, torch.tensor([[-2.0, 0.0, 0.0]]), atol=1e-6, rtol=0)  # what the EE exerts
    assert frame.ee_state(None).rotation is None


def test_one_candidate_axes_table():
    from tac_maniskill import keypoints

    obj = _rot_z(0.4)[None].double()
    table = candidate_axes(obj)
    assert keypoints.candidate_axes is candidate_axes
    assert table.shape == (1, 3, 6) and table.dtype == torch.float64
    torch.testing.assert_close(table[:, :, 3:], obj)
