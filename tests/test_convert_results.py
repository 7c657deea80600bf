"""scripts/convert_results_to_exp_names.py: results filed under run labels become runs named by
their config, once, losing no number; the committed results are converted."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

import report

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("convert_results_under_test", ROOT / "scripts" / "convert_results_to_exp_names.py")
convert = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = convert
spec.loader.exec_module(convert)


def _history(final: float, sampled: bool = True) -> list:
    last = {"env_steps": 60_000, "success_rate": final, **({"success_rate_sampled": final} if sampled else {})}
    return [{"env_steps": 0, "success_rate": 0.0}, last]


def _labelled_results(root: Path) -> Path:
    """A results folder as the label-era report left it."""
    results = root / "ppo"
    for label, seed, final in (("tac_manual+minibatch4", 0, 0.4), ("tac_manual+minibatch4", 1, 0.6),
                               ("tac_keypoints_axes-init-demos", 0, 1.0), ("tac_keypoints_axes-mb60+update120", 3, 0.2)):
        path = results / "runs" / "TAC-BlockTumble-v1" / label / f"seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(_history(final, sampled=label != "tac_keypoints_axes-mb60+update120")))
    sampled = results / "sampled" / "TAC-BlockTumble-v1" / "tac_keypoints_axes-mb60+update120" / "seed3.json"
    sampled.parent.mkdir(parents=True)
    sampled.write_text(json.dumps({"deterministic": False, "success_rate": 0.8}))
    (results / "summary.json").write_text(json.dumps({"TAC-BlockTumble-v1": {"tac_manual+minibatch4": {"mean": 0.5},
                                                                             "random_tac_manual": {"mean": 0.2}}}))
    return results


def test_labelled_histories_become_runs_with_their_config(tmp_path):
    results = _labelled_results(tmp_path)
    assert convert.main(["--results", str(results), "--check"]) == 1
    done = convert.convert(results)
    assert len(done) == 4 + 1 + 1
    block = results / "runs" / "TAC-BlockTumble-v1"
    assert sorted(p.name for p in block.iterdir()) == ["tac_keypoints_axes_from_clone_demos", "tac_keypoints_axes_update120_minibatch60",
                                                       "tac_manual_minibatch4"]
    run = json.loads((block / "tac_keypoints_axes_from_clone_demos" / "seed0.json").read_text())
    assert run["evals"] == _history(1.0)
    config = run["config"]
    assert (config["exp_name"], config["method"], config["seed"], config["converted_from"]) == (
        "tac_keypoints_axes_from_clone_demos", "tac_keypoints_axes", 0, "tac_keypoints_axes-init-demos")
    assert config["init_from"] == "runs/bc/clones/TAC-BlockTumble-v1_s0.zip" and config["demos"].endswith("_s0.demos.npz")
    assert (config["rollout_envs"], config["obs_norm"], config["reward_norm"], config["ent_coef"], config["learning_rate"]) == (
        0, "none", False, 0.0, 5e-5)
    mb60 = json.loads((block / "tac_keypoints_axes_update120_minibatch60" / "seed3.json").read_text())["config"]
    assert (mb60["minibatch_size"], mb60["total_steps"], mb60["priority_levels"]) == (60, 60_000, 2)
    assert (results / "sampled" / "TAC-BlockTumble-v1" / "tac_keypoints_axes_update120_minibatch60" / "seed3.json").exists()
    assert not (results / "sampled" / "TAC-BlockTumble-v1" / "tac_keypoints_axes-mb60+update120").exists()
    assert json.loads((results / "summary.json").read_text()) == {"TAC-BlockTumble-v1": {"tac_manual_minibatch4": {"mean": 0.5},
                                                                                        "random_tac_manual": {"mean": 0.2}}}
    assert convert.convert(results) == [] and convert.main(["--results", str(results), "--check"]) == 0  # once
    # the report reads them, grouped by config, the sampled evaluation found under the new name
    summary = report.main(report.Args(run_dir=[tmp_path / "none"], out=results, sampled_dir=results / "sampled", clone_dir=None,
                                      random_dir=None))["TAC-BlockTumble-v1"]
    assert (summary["tac_manual_minibatch4"]["mean"], summary["tac_manual_minibatch4"]["seeds"]) == (0.5, 2)
    assert summary["tac_manual_minibatch4"]["settings"] == {"rollout_envs": 0, "reward_norm": False, "obs_norm": "none"}
    assert summary["tac_keypoints_axes_update120_minibatch60"]["sampled"]["mean"] == 0.8
    assert summary["tac_keypoints_axes_from_clone_demos"]["settings"]["init_from"] is True
    headline = (results / "headline.md").read_text()
    assert "| TAC-BlockTumble-v1 | tac_manual | no finished run | – | – | 0.500 / 0.500 (2) | – |" in headline
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | no finished run | – | – | – | 1.000 / 1.000 (1) |" in headline


def test_an_unknown_label_converts_nothing(tmp_path):
    results = _labelled_results(tmp_path)
    odd = results / "runs" / "TAC-BlockTumble-v1" / "tac_manual-L3" / "seed0.json"
    odd.parent.mkdir()
    odd.write_text(json.dumps(_history(0.1)))
    with pytest.raises(ValueError, match=r"labels with no conversion rule: \['tac_manual-L3'\]"):
        convert.convert(results)
    assert (results / "runs" / "TAC-BlockTumble-v1" / "tac_manual+minibatch4" / "seed0.json").exists()


def test_the_committed_results_are_converted():
    assert convert.main(["--results", str(ROOT / "results" / "ppo"), "--check"]) == 0
