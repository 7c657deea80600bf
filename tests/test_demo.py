"""The main job: demo.py with a shipped policy (descriptor keypoints) and the scripted fallback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import demo


def _run_shipped_policy(env_id: str, out: Path, monkeypatch) -> dict:
    """demo.py on held-out variation 0 of one task, which must ship a descriptor-keypoint policy that solves it."""
    assert demo.shipped_policy(env_id) is not None, f"assets/policies must ship the {env_id} policy"
    monkeypatch.setattr(demo, "TASKS", {env_id: demo.TASKS[env_id]})
    summary = demo.main(demo.Args(out=out, variations=[0]))
    s = summary[env_id]
    assert s["policy"].startswith("PPO tac_keypoints_axes") and "descriptor" in s["policy"]
    assert s["success_rate"] == 1.0
    return summary


def test_demo_runs_the_shipped_button_policy_and_writes_the_figures(tmp_path, monkeypatch):
    summary = _run_shipped_policy("TAC-ButtonPress-v1", tmp_path, monkeypatch)
    for name in ("objects.png", "keypoints_TAC-ButtonPress-v1.png", "TAC-ButtonPress-v1.mp4"):
        assert (tmp_path / name).stat().st_size > 1000
    assert "| TAC-ButtonPress-v1 | PPO" in (tmp_path / "summary.md").read_text()
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_demo_runs_the_shipped_block_policy(tmp_path, monkeypatch):
    _run_shipped_policy("TAC-BlockTumble-v1", tmp_path, monkeypatch)


def test_demo_falls_back_to_the_scripted_solver_and_refuses_a_wrong_policy(tmp_path, monkeypatch):
    monkeypatch.setattr(demo, "TASKS", {"TAC-BlockTumble-v1": demo.TASKS["TAC-BlockTumble-v1"]})
    policies = tmp_path / "policies"
    policies.mkdir()
    summary = demo.main(demo.Args(out=tmp_path / "a", variations=[9], policy_dir=policies))
    assert "scripted" in summary["TAC-BlockTumble-v1"]["policy"]
    # a button policy filed under the block's name is refused
    src = demo.shipped_policy("TAC-ButtonPress-v1")
    shutil.copy(src, policies / "TAC-BlockTumble-v1_tac_keypoints_axes.zip")
    shutil.copy(src.with_suffix(".json"), policies / "TAC-BlockTumble-v1_tac_keypoints_axes.json")
    with pytest.raises(ValueError, match="holds a TAC-ButtonPress-v1"):
        demo.main(demo.Args(out=tmp_path / "b", variations=[9], policy_dir=policies))
    with pytest.raises(ValueError, match="allowed 0..14"):
        demo.main(demo.Args(out=tmp_path / "c", variations=[15]))
