"""JitteredHandleKeypoint: a per-episode point of the lever, fixed in the handle frame, seeded by the episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.keypoints.jitter import JitteredHandleKeypoint
from tac_maniskill.keypoints.provider import resolve_provider


@pytest.mark.parametrize("family", ["simple", "config_b"])
def test_the_point_stays_on_the_lever_moves_with_it_and_is_seeded_by_the_episode(family):
    env = gym.make("TAC-DoorOpen-v1", obs_mode="state", split="test", variation=1, handle_family=family)
    u = env.unwrapped
    p = JitteredHandleKeypoint()
    offsets, points = [], {}
    for seed in (0, 1, 2, 0):
        env.reset(seed=seed)
        kp = p(u)
        assert kp.shape == (1, 1, 3)
        off = p.offsets_local(u)[0]
        names = list(u.keypoint_names)
        local = torch.einsum("bij,bki->bkj", u.object_axes(), u.semantic_keypoints())[0]  # handle-frame coordinates
        length = float(local[names.index("handle_end"), 1] - local[names.index("handle_root"), 1])
        half = float(local[names.index("handle_top"), 2] - local[names.index("handle_middle"), 2])
        assert -0.15 * length - 1e-6 <= float(off[1]) <= 0.15 * length + 1e-6  # along the lever
        assert -0.5 * half - 1e-6 <= float(off[2]) <= 1e-6 and -0.5 * half - 1e-6 <= float(off[0]) <= 1e-6  # down, toward the robot
        offsets.append(off.clone())
        points[seed] = kp.clone()
        # during the episode the point keeps its place on the handle
        for _ in range(3):
            env.step(np.zeros(env.action_space.shape, dtype=np.float32))
            top = u.semantic_keypoints()[0, names.index("handle_top")]
            assert torch.allclose(p(u)[0, 0], top + u.object_axes()[0] @ off, atol=1e-6)
    assert torch.allclose(offsets[0], offsets[3])  # the same episode seed, the same offset
    assert not torch.allclose(offsets[0], offsets[1]) and not torch.allclose(offsets[1], offsets[2])
    env.close()


def test_named_and_checked():
    assert isinstance(resolve_provider("jittered:handle_top"), JitteredHandleKeypoint)
    with pytest.raises(ValueError, match="along"):
        JitteredHandleKeypoint(along=(0.2, 0.1))
    with pytest.raises(ValueError, match="down"):
        JitteredHandleKeypoint(down=-1.0)
    env = gym.make("TAC-DoorOpen-v1", obs_mode="state", split="test", variation=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown keypoint name 'knob_tip'"):
        JitteredHandleKeypoint("knob_tip")(env.unwrapped)
    env.close()
