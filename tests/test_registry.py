"""The task registry (tac_maniskill.tasks) and the per-task views derived from it keep the values
they had when they were set in each module."""

import pytest

from tac_maniskill.controllers.action import GRIPPER_CLOSED, GRIPPER_OPEN
from tac_maniskill.controllers.sets import _DEFAULT_GRIPPER, KEYPOINT_NAMES, TASK_GAINS, TASK_REFRESH, TASKS
from tac_maniskill.controllers.specs import Gains
from tac_maniskill.envs.block_tumble import BlockTumbleEnv
from tac_maniskill.envs.button_press import ButtonPressEnv
from tac_maniskill.envs.door_open import DoorOpenEnv
from tac_maniskill.keypoints.capture import FAMILIES
from tac_maniskill.tasks import ENV_IDS, REGISTRY, task, task_by_key
from tac_maniskill.rl.envs import EPISODE_POLICY_STEPS, PRIORITY_LEVELS
from tac_maniskill.rl.presets import PAPER_PPO, PPOSettings

BUTTON, BLOCK, DOOR = "TAC-ButtonPress-v1", "TAC-BlockTumble-v1", "TAC-DoorOpen-v1"


def test_the_training_views():
    assert ENV_IDS == (BUTTON, BLOCK, DOOR)
    assert EPISODE_POLICY_STEPS == {BUTTON: 120, BLOCK: 120, DOOR: 240}
    assert PRIORITY_LEVELS == {BUTTON: 1, BLOCK: 2, DOOR: 2}
    assert PAPER_PPO == {BUTTON: PPOSettings(), BLOCK: PPOSettings(vf_coef=0.1),
                         DOOR: PPOSettings(n_steps=240, ent_coef=0.01, n_minibatches=40)}


def test_the_controller_views():
    assert TASKS == ("button_press", "block_tumble", "door_open")
    assert KEYPOINT_NAMES == {
        "button_press": ("button_center", "button_rim"),
        "block_tumble": tuple(f"near_edge_{i}" for i in range(5)) + tuple(f"top_center_{i}" for i in range(5)),
        "door_open": ("handle_root", "handle_middle", "handle_end", "handle_top"),
    }
    assert TASK_GAINS == {"button_press": Gains(f_d=40.0, k_f=1.5e-4), "block_tumble": Gains(f_d=100.0, k_f=1.5e-4),
                          "door_open": Gains(f_d=80.0, k_f=1.5e-4, curl_speed=0.015)}
    assert TASK_REFRESH == {"button_press": "reset", "block_tumble": "policy_step", "door_open": "policy_step"}
    assert _DEFAULT_GRIPPER == {"button_press": GRIPPER_CLOSED, "block_tumble": GRIPPER_CLOSED, "door_open": GRIPPER_OPEN}


def test_the_script_views():
    import demo
    import report
    import train_ppo

    from tac_maniskill.scripted import TASK_OF_ENV

    assert train_ppo.DEFAULT_BUDGET == {BUTTON: 100_000, BLOCK: 500_000, DOOR: 1_000_000}
    assert TASK_OF_ENV == {BUTTON: "button_press", BLOCK: "block_tumble", DOOR: "door_open"}
    assert demo.TASKS == {BUTTON: ("button_press", "default"), BLOCK: ("block_tumble", "default"), DOOR: ("door_open", "simple")}
    assert report.PAPER == {
        BUTTON: {"ee_space": (0.98, 0.01), "tac_manual": (1.0, 0.0), "tac_keypoints_axes": (1.0, 0.0)},
        BLOCK: {"ee_space": (0.487, 0.26), "tac_manual": (0.96, 0.03), "tac_keypoints_axes": (0.932, 0.04)},
        DOOR: {"ee_space": (0.0, 0.0), "tac_manual": (0.97, 0.01), "tac_keypoints_axes": (0.94, 0.05)},
    }
    assert {name: (f.task, f.env_id) for name, f in FAMILIES.items()} == {
        "button": ("button_press", BUTTON), "block": ("block_tumble", BLOCK), "door": ("door_open", DOOR)}


@pytest.mark.parametrize("env_cls", [ButtonPressEnv, BlockTumbleEnv, DoorOpenEnv])
def test_records_agree_with_the_envs(env_cls):
    t = task_by_key(env_cls.TASK)
    assert REGISTRY[t.env_id] is t
    assert env_cls.DEFAULT_GROUP == t.default_group


def test_unknown_ids_are_named():
    with pytest.raises(ValueError, match="TAC-ButtonPress-v1"):
        task("TAC-Nope-v1")
    with pytest.raises(ValueError, match="door_open"):
        task_by_key("nope")
