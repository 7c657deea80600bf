"""door_pose_failures.py: held-out door episodes regrouped by the pose their seed draws."""

from __future__ import annotations

import json

import pytest

import door_pose_failures


def _eval(path, results, family="config_a"):
    path.write_text(json.dumps({"env_id": "TAC-DoorOpen-v1", "handle_family": family, "results": results}))
    return path


def test_failures_are_counted_per_episode_and_binned_by_where_the_handle_is(tmp_path):
    a = _eval(tmp_path / "a.json", [{"variation": 0, "episode": 0, "success": True}, {"variation": 0, "episode": 1, "success": False}])
    b = _eval(tmp_path / "b.json", [{"variation": 0, "episode": 0, "success": False}, {"variation": 0, "episode": 1, "success": False}])
    out = door_pose_failures.main(door_pose_failures.Args(evals=[a, b], y_edges=[0.06], out=tmp_path / "out.json"))
    assert out["handle_family"] == "config_a"
    first, second = out["episodes"]
    assert (first["runs"], first["failures"], second["runs"], second["failures"]) == (2, 1, 2, 2)
    assert first["handle_top"] != second["handle_top"]  # another seed, another pose
    assert 0.15 <= first["door_x"] <= 0.20 and abs(first["door_yaw"]) <= 0.12 + 1e-4  # door_open's ranges
    # the shoulder is 0.333 m above the base at x = -0.615: the handle is 0.6-0.85 m from it
    x, y, z = first["handle_top"]
    assert abs(first["reach_m"] - ((x + 0.615) ** 2 + y ** 2 + (z - 0.333) ** 2) ** 0.5) < 0.01
    # the same seed draws the same pose again
    again = door_pose_failures.episode_poses({(0, 1): None}, "config_a")
    assert again[0, 1]["handle_top"] == second["handle_top"]
    low, high = out["bins"]
    assert low["runs"] + high["runs"] == 4 and low["failures"] + high["failures"] == 3
    assert json.loads((tmp_path / "out.json").read_text())["bins"] == out["bins"]
    assert sum(c["runs"] for c in out["reach_bins"]) == 4 and len(out["cross_bins"]) == 3 * 2
    assert sum(c["failures"] for c in out["cross_bins"]) == 3


def test_bins_count_runs_and_failures_per_cell_and_across_two_measures():
    eps = [{"y": 0.01, "r": 0.70, "runs": 3, "failures": 0}, {"y": 0.05, "r": 0.70, "runs": 3, "failures": 1},
           {"y": 0.05, "r": 0.80, "runs": 2, "failures": 2}]
    by_y = door_pose_failures.bin_failures(eps, {"y": (lambda e: e["y"], [0.04])})
    assert [(c["y"], c["runs"], c["failures"], c["success"]) for c in by_y] == [([None, 0.04], 3, 0, 1.0), ([0.04, None], 5, 3, 0.4)]
    cross = door_pose_failures.bin_failures(eps, {"r": (lambda e: e["r"], [0.76]), "y": (lambda e: e["y"], [0.04])})
    assert [(c["r"], c["y"], c["episodes"], c["success"]) for c in cross] == [
        ([None, 0.76], [None, 0.04], 1, 1.0), ([None, 0.76], [0.04, None], 1, 0.6667),
        ([0.76, None], [None, 0.04], 0, None), ([0.76, None], [0.04, None], 1, 0.0)]


def test_bad_evaluations_are_refused(tmp_path):
    block = tmp_path / "block.json"
    block.write_text(json.dumps({"env_id": "TAC-BlockTumble-v1", "results": []}))
    with pytest.raises(ValueError, match="not a held-out evaluation of TAC-DoorOpen-v1"):
        door_pose_failures.main(door_pose_failures.Args(evals=[block]))
    a = _eval(tmp_path / "a.json", [], "config_a")
    b = _eval(tmp_path / "b.json", [], "config_b")
    with pytest.raises(ValueError, match="several handle families"):
        door_pose_failures.main(door_pose_failures.Args(evals=[a, b]))
    with pytest.raises(ValueError, match="--handle-family 'config_b', but the evaluations are of 'config_a'"):
        door_pose_failures.main(door_pose_failures.Args(evals=[a], handle_family="config_b"))
    with pytest.raises(ValueError, match="at least one"):
        door_pose_failures.main(door_pose_failures.Args(evals=[]))
