"""baselines/with_variation_group.py: the registry default it sets and the assets overlay it builds."""

from __future__ import annotations

import gymnasium as gym
import pytest
import with_variation_group as W

import tac_maniskill  # noqa: F401  (registers the tasks)


def test_overlay_swaps_one_family_model_and_reference(tmp_path):
    assets = tmp_path / "assets"
    (assets / "descriptors").mkdir(parents=True)
    for name in ("door.pt", "door_varied.pt", "block.pt"):
        (assets / "descriptors" / name).write_text(name)
    for folder in ("door", "door_varied", "variations"):
        (assets / folder).mkdir()
        (assets / folder / "reference_pixels.json").write_text(folder)
    ckpt, ref = assets / "descriptors" / "door_varied.pt", assets / "door_varied"
    out = W.overlay_assets(ckpt, ref, "door", tmp_path / "overlay", assets)
    assert (out / "descriptors" / "door.pt").read_text() == "door_varied.pt"
    assert (out / "descriptors" / "block.pt").read_text() == "block.pt"
    assert (out / "door" / "reference_pixels.json").read_text() == "door_varied"
    assert (out / "variations" / "reference_pixels.json").read_text() == "variations"
    assert W.overlay_assets(ckpt, ref, "door", tmp_path / "overlay", assets) == out  # built again: the same links
    with pytest.raises(FileNotFoundError, match="door_curved"):
        W.overlay_assets(assets / "descriptors" / "door_curved.pt", ref, "door", tmp_path / "o2", assets)


def test_group_default_reaches_gym_make():
    spec = gym.spec("TAC-BlockTumble-v1")
    saved = dict(spec.kwargs)
    try:
        assert W.set_group_default("TAC-BlockTumble-v1", "varied") == {"variation_group": "varied"}
        env = gym.make("TAC-BlockTumble-v1", obs_mode="state", split="test", variation=0)
        assert env.unwrapped.variation_group == "varied"
        env.close()
        with pytest.raises(ValueError, match=r"--group 'twisted' for TAC-DoorOpen-v1: allowed \['simple'"):
            W.set_group_default("TAC-DoorOpen-v1", "twisted")
    finally:
        spec.kwargs.clear()
        spec.kwargs.update(saved)
