"""The variation groups reach the benchmark and evaluation scripts (no simulator)."""

from __future__ import annotations

import bench_keypoints

from tac_maniskill import assets

TASK_OF_ENV = {"TAC-ButtonPress-v1": "button_press", "TAC-BlockTumble-v1": "block_tumble", "TAC-DoorOpen-v1": "door_open"}


def test_every_bench_keypoints_group_names_a_shipped_variation_group():
    assert {f"{env_id}/varied" for env_id in TASK_OF_ENV} <= set(bench_keypoints.GROUPS)
    for label, (_, kwargs) in bench_keypoints.GROUPS.items():
        env_id = label.split("/")[0]
        group = kwargs.get("handle_family", kwargs.get("variation_group", "default"))
        assert label == env_id or label.endswith(f"/{group}")
        assert len(assets.load_variations(TASK_OF_ENV[env_id], "test", group)) == 15
