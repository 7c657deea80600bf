"""The scripted TAC (Keypoints+Axes) solvers succeed through TACWrapper on a few test variations.

Two variations per task. For the door, variation 0 loses its grip while pulling and re-takes
the lever (exercising the whole phase machine) and variation 1 opens in one go. For the block,
2 is deeper than tall (it slides unless the finger rises while it pushes) and 9 is not. The
door also opens with its four-controller plan sent two at a time (``--max-levels 2``), the
level count its PPO policies train with.
"""

import json
from types import SimpleNamespace

import pytest

from scripted_tac import Args, main

import torch

from tac_maniskill.scripted import (DoorScript, RobustSingleKeypointDoorScript, SingleKeypointBlockScript, SingleKeypointDoorScript,
                                    TwoLevelDoorScript,
                                    TwoLevelRobustSingleKeypointDoorScript, chunk_plan)

CASES = {
    "TAC-ButtonPress-v1": [0, 1],
    "TAC-BlockTumble-v1": [2, 9],  # 2: deeper than tall, the hard kind
    "TAC-DoorOpen-v1": [0, 1],
}


@pytest.mark.parametrize("env_id", list(CASES))
def test_scripted_solver_succeeds(env_id, tmp_path):
    out = tmp_path / "result.json"
    result = main(Args(env_id=env_id, split="test", out=out, variations=CASES[env_id]))
    saved = json.loads(out.read_text())
    assert saved["env_id"] == env_id and saved["controllers"] == "keypoints+axes"
    assert [r["variation"] for r in saved["results"]] == CASES[env_id]
    for r in saved["results"]:
        assert r["success"], r
        assert 0 < r["steps"] <= r["control_steps"] <= 2 * r["steps"]
    assert result["success_rate"] == saved["success_rate"] == 1.0


def test_video_is_written(tmp_path):
    result = main(Args(env_id="TAC-ButtonPress-v1", out=tmp_path / "r.json", video_dir=tmp_path / "videos", video_size=128, variations=[10]))
    video = tmp_path / "videos" / "TAC-ButtonPress-v1_test_10.mp4"
    assert video.exists() and video.stat().st_size > 1000
    assert result["results"][0]["video"] == str(video)


def test_chunk_plan_round_robin():
    plan = ("a", "b", "c", "d", "e")
    assert [chunk_plan(plan, 2, k) for k in range(4)] == [("a", "b"), ("c", "d"), ("e",), ("a", "b")]
    assert chunk_plan(plan, 5, 3) == plan
    assert chunk_plan((), 2, 1) == ()


def test_door_opens_with_two_levels(tmp_path):
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", out=tmp_path / "r.json", variations=[1], max_levels=2))
    assert result["priority_levels"] == 2
    assert result["success_rate"] == 1.0, result["results"]


def test_manual_door_set_carries_the_two_level_plan(tmp_path):
    """TAC (Manual)'s door controllers can do what the plan does two at a time: on variations
    6 and 12 the plan without the sideways line-up (the paper's 8 controllers) failed."""
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", out=tmp_path / "r.json", variations=[6, 12], max_levels=2,
                       controller_set="manual"))
    assert result["controllers"] == "manual" and result["num_controllers"] == 9
    assert result["success_rate"] == 1.0, result["results"]
    with pytest.raises(ValueError, match="--controller-set 'axes'"):
        main(Args(env_id="TAC-DoorOpen-v1", out=tmp_path / "b.json", controller_set="axes"))


def test_manual_block_set_tips_a_deep_block(tmp_path):
    """Variation 2 is deeper than tall: it tips only if the finger rises while it pushes, which
    the paper's 10 manual block controllers cannot do (the 11th, ``force(z_obj)@kp7``, can)."""
    result = main(Args(env_id="TAC-BlockTumble-v1", split="test", out=tmp_path / "r.json", variations=[2], controller_set="manual"))
    assert result["controllers"] == "manual" and result["num_controllers"] == 11
    assert result["success_rate"] == 1.0, result["results"]


def test_single_keypoint_door_plan_opens_config_b(tmp_path):
    """One keypoint (handle_top) and curls about the handle frame's origin open even the
    config_b handles, whose root is too tall to grasp: the plan the single-keypoint policy
    (and the keypoints learned for it) can follow."""
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", out=tmp_path / "r.json", variations=[1], max_levels=2,
                       handle_family="config_b", single_keypoint=True))
    assert result["keypoints"] == "ground_truth:handle_top" and result["num_controllers"] == 30
    assert result["success_rate"] == 1.0, result["results"]
    with pytest.raises(ValueError, match="--single-keypoint: allowed only for"):
        main(Args(env_id="TAC-ButtonPress-v1", out=tmp_path / "b.json", single_keypoint=True))


def test_single_keypoint_block_plan_tumbles_a_deep_tall_block(tmp_path, monkeypatch):
    """With ``top_center_2`` alone (the single-keypoint policy's controllers) the plan descends
    behind the block and pushes its near top edge: test block 4 (15.7 cm deep, 14.8 cm tall), the
    one the single-keypoint PPO policy pushes out of the arm's reach, tumbles."""
    phases = _spy_phases(monkeypatch, SingleKeypointBlockScript)
    result = main(Args(env_id="TAC-BlockTumble-v1", split="test", out=tmp_path / "r.json", variations=[4], single_keypoint=True))
    assert result["keypoints"] == "ground_truth:top_center_2" and result["num_controllers"] == 4
    assert result["priority_levels"] == 2
    assert result["success_rate"] == 1.0, result["results"]
    assert phases == {"descend", "push"}
    with pytest.raises(ValueError, match="--robust-plan: allowed only for"):
        main(Args(env_id="TAC-BlockTumble-v1", out=tmp_path / "b.json", single_keypoint=True, robust_plan=True))


def test_two_level_door_plan_never_needs_round_robin(tmp_path, monkeypatch):
    """The plan behaviour clones of the door copy (``--two-level-plan``): no step asks for more
    than two controllers, so the wrapper never cuts a plan into chunks a memoryless policy would
    have to tell apart. Variation 0 loses its grip and re-takes the lever: every phase runs."""
    lengths, phases = [], set()
    act = TwoLevelDoorScript.act

    def spy(self, view):
        names = act(self, view)
        lengths.append(len(names))
        phases.add(self.phase)
        return names

    monkeypatch.setattr(TwoLevelDoorScript, "act", spy)
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", out=tmp_path / "r.json", variations=[0], two_level_plan=True))
    assert result["priority_levels"] == 2
    assert result["success_rate"] == 1.0, result["results"]
    assert max(lengths) == 2
    assert {"orient", "reach", "turn", "close", "pull", "pull_free", "reopen", "realign"} <= phases, phases
    with pytest.raises(ValueError, match="--two-level-plan: allowed only for"):
        main(Args(env_id="TAC-BlockTumble-v1", out=tmp_path / "b.json", two_level_plan=True))
    with pytest.raises(ValueError, match="--two-level-plan: the 4-keypoint plan"):
        main(Args(env_id="TAC-DoorOpen-v1", out=tmp_path / "b.json", two_level_plan=True, single_keypoint=True))


def _spy_phases(monkeypatch, cls) -> set:
    phases = set()
    act = cls.act

    def spy(self, view):
        names = act(self, view)
        phases.add(self.phase)
        return names

    monkeypatch.setattr(cls, "act", spy)
    return phases


def test_two_level_door_plan_opens_the_varied_shapes_that_stop_the_fingers(tmp_path, monkeypatch):
    """Held-out doors of the ``varied`` group: variation 1's L-shaped crank drops 4.6 cm at the
    tip, in front of the lower finger (the reach backs off, ducks under handle_top and creeps
    in); on variation 0 (a config_a paddle on a back plate) the arm stops moving while reaching
    and pulling with the pointing rotation (it creeps and drags without it); on variation 14 (a
    lever curved by 72 degrees) the fingers slip along the steep section if they keep closing."""
    phases = _spy_phases(monkeypatch, TwoLevelDoorScript)
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", out=tmp_path / "r.json", variations=[0, 1, 14],
                       handle_family="varied", two_level_plan=True))
    assert result["success_rate"] == 1.0, result["results"]
    assert {"back", "duck", "creep", "drag"} <= phases, phases


def test_single_keypoint_door_plan_keeps_its_reach(tmp_path, monkeypatch):
    """The single-keypoint plan (what the single-keypoint policies were cloned from) keeps the
    reach it had: none of the varied shapes' fallbacks."""
    assert SingleKeypointDoorScript.ROBUST_REACH is False and TwoLevelDoorScript.ROBUST_REACH is True
    phases = _spy_phases(monkeypatch, SingleKeypointDoorScript)
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", out=tmp_path / "r.json", variations=[0], max_levels=2,
                       single_keypoint=True))
    assert result["success_rate"] == 1.0, result["results"]
    assert not {"back", "duck", "creep", "drag"} & phases, phases


def test_variation_group_of_button_and_block(tmp_path):
    result = main(Args(env_id="TAC-ButtonPress-v1", split="test", out=tmp_path / "r.json", variations=[0], variation_group="varied"))
    assert result["variation_group"] == "varied" and result["success_rate"] == 1.0, result["results"]
    with pytest.raises(ValueError, match=r"variation group 'curved' for TAC-BlockTumble-v1: allowed \['default', 'varied'\]"):
        main(Args(env_id="TAC-BlockTumble-v1", out=tmp_path / "b.json", variation_group="curved"))
    with pytest.raises(ValueError, match="--handle-family 'varied' is for TAC-DoorOpen-v1, not TAC-BlockTumble-v1"):
        main(Args(env_id="TAC-BlockTumble-v1", out=tmp_path / "b.json", handle_family="varied"))


def test_bad_max_levels(tmp_path):
    with pytest.raises(ValueError, match="--max-levels 0"):
        main(Args(env_id="TAC-DoorOpen-v1", out=tmp_path / "r.json", max_levels=0))


def _reaching(cls, steps: int, moved: float):
    """A door script ``steps`` policy steps into reaching whose TCP moved ``moved`` m over the last two."""
    script = cls()
    script.reset()
    script.phase, script.in_phase = "reach", steps
    script.tcp_history = [torch.zeros(3), torch.zeros(3), torch.tensor([moved, 0.0, 0.0])]
    return script


def test_robust_single_keypoint_reach_ends_where_the_hand_stops_on_the_lever():
    """TCP minus keypoint in object axes (x: normal to the door, y: along the lever, z: up).
    Seen on config_a: a finger touching the paddle pushes the hand 2.6 cm along the lever and
    holds it there (the earlier reach never ends), or the reach ends 9 mm short of the point's
    plane with the fingers in front of the paddle (the turn then pushes the lever off them)."""
    along = torch.tensor([0.001, 0.026, -0.002])
    short = torch.tensor([-0.009, 0.001, 0.001])
    assert _reaching(RobustSingleKeypointDoorScript, 20, 0.0)._reached(None, along)
    assert not _reaching(RobustSingleKeypointDoorScript, 20, 0.01)._reached(None, along)  # still moving: keep reaching
    assert not _reaching(RobustSingleKeypointDoorScript, 5, 0.0)._reached(None, along)  # too early to call it stopped
    assert not _reaching(RobustSingleKeypointDoorScript, 20, 0.0)._reached(None, torch.tensor([0.001, 0.026, -0.015]))  # below the lever
    assert not _reaching(RobustSingleKeypointDoorScript, 20, 0.0)._reached(None, torch.tensor([0.001, 0.045, 0.0]))  # past 4 cm along it
    assert not _reaching(RobustSingleKeypointDoorScript, 20, 0.01)._reached(None, short)
    assert _reaching(RobustSingleKeypointDoorScript, 20, 0.01)._reached(None, torch.tensor([-0.003, 0.01, 0.005]))
    assert _reaching(RobustSingleKeypointDoorScript, 1, 0.01)._reached(None, torch.tensor([0.003, 0.002, 0.003]))  # at the point
    # the earlier plans keep their reach: 9 mm short counts as there, 2.6 cm along does not
    for cls in (SingleKeypointDoorScript, DoorScript):
        assert _reaching(cls, 20, 0.01)._reached(None, short) and not _reaching(cls, 20, 0.0)._reached(None, along)
    assert RobustSingleKeypointDoorScript.ROBUST_REACH and not RobustSingleKeypointDoorScript.DUCK_UNDER


def test_robust_single_keypoint_plan_needs_the_single_keypoint_plan(tmp_path):
    with pytest.raises(ValueError, match="--robust-plan: the door's single-keypoint plan only; add --single-keypoint"):
        main(Args(env_id="TAC-DoorOpen-v1", out=tmp_path / "b.json", robust_plan=True))


def test_two_level_robust_plan_ends_a_stalled_creep_near_the_point():
    """Creeping onto the point's plane, the hand stops 2.2 cm from it (seen on config_a paddles:
    a clone of the counted exit crept there until time ran out). The two-level robust plan turns
    from there as soon as the hand has stopped; the robust plan waits out CREEP_STEPS; a hand
    still moving keeps creeping."""
    r = torch.tensor([-0.02, 0.01, 0.0])
    view = SimpleNamespace(rel=lambda k: r, scalar=lambda key: 0.0, contact=0.0, controller_names=["force(x_obj)@kp0"])

    def creeping(cls, moved):
        script = _reaching(cls, 4, moved)
        script.phase = "creep"
        script.transition(view)
        return script.phase

    assert creeping(TwoLevelRobustSingleKeypointDoorScript, 0.0) == "turn"
    assert creeping(TwoLevelRobustSingleKeypointDoorScript, 0.01) == "creep"
    assert creeping(RobustSingleKeypointDoorScript, 0.0) == "creep"
    far = _reaching(TwoLevelRobustSingleKeypointDoorScript, 4, 0.0)
    far.phase, r[1] = "creep", 0.04  # stopped, but 4.5 cm from the point: not on the lever yet
    far.transition(view)
    assert far.phase == "creep"


def test_two_level_robust_plan_opens_a_tight_paddle_two_controllers_a_step(tmp_path, monkeypatch):
    """config_a held-out door 10 (the tightest standoff) with the jitter-free point: opened, and
    no step asks for more than two controllers (no round-robin chunks for a clone to guess)."""
    lengths = []
    act = TwoLevelRobustSingleKeypointDoorScript.act

    def spy(self, view):
        names = act(self, view)
        lengths.append(len(names))
        return names

    monkeypatch.setattr(TwoLevelRobustSingleKeypointDoorScript, "act", spy)
    result = main(Args(env_id="TAC-DoorOpen-v1", split="test", handle_family="config_a", out=tmp_path / "r.json", variations=[10],
                       single_keypoint=True, robust_plan=True, two_level_plan=True))
    assert result["priority_levels"] == 2 and result["keypoints"] == "ground_truth:handle_top"
    assert result["success_rate"] == 1.0, result["results"]
    assert lengths and max(lengths) == 2
