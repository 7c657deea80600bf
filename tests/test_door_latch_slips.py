"""door_latch_slips.py: a pull that moves the latched door past LATCH_ENGAGE within a physics step
is counted as a slip (and held); an opening torque the latch holds within that angle is not."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch

import door_latch_slips
import tac_maniskill  # noqa: F401  (registers the tasks)


@pytest.mark.parametrize("stiffness, slips", [(60.0, False), (1e5, True)])
def test_slips_are_steps_that_moved_the_latched_door_past_its_engage_angle(stiffness, slips):
    env = gym.make("TAC-DoorOpen-v1", obs_mode="state", split="test", variation=0)
    env.reset(seed=0)
    u = env.unwrapped
    hinge, _ = u.door.active_joints
    hinge.set_drive_properties(stiffness=stiffness, damping=1.0)  # an opening torque toward 1 rad
    hinge.set_drive_target(torch.tensor([1.0]))
    with door_latch_slips.SlipCounter() as counter:
        for _ in range(5):
            env.step(torch.zeros(7))
    assert (counter.n > 0) == slips
    assert u.door_angle().item() == pytest.approx(0.0, abs=1e-6)  # held either way
    env.close()


def test_refuses_a_policy_of_another_task(tmp_path):
    ckpt = tmp_path / "p.zip"
    ckpt.write_bytes(b"")
    (tmp_path / "p.json").write_text('{"env_id": "TAC-BlockTumble-v1", "method": "ee_space"}')
    with pytest.raises(ValueError, match="trained on TAC-BlockTumble-v1; the latch is TAC-DoorOpen-v1's"):
        door_latch_slips.main(door_latch_slips.Args(checkpoint=ckpt))
