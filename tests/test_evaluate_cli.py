"""baselines/evaluate.py on checkpoints without run metadata and on checkpoints whose policy
does not fit the env: explicit flags, and a space check before any rollout."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from tac_maniskill.rl.envs import make_policy_env

ROOT = Path(__file__).resolve().parents[1]


def _load_evaluate():
    spec = importlib.util.spec_from_file_location("evaluate_cli_under_test", ROOT / "baselines" / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve the Args annotations through it
    spec.loader.exec_module(module)
    return module


evaluate = _load_evaluate()


def _save_policy(path: Path, env_id: str, method: str, **kw) -> Path:
    """An untrained SB3 PPO policy for ``env_id``/``method`` saved at ``path`` (nothing beside it)."""
    from stable_baselines3 import PPO

    env = make_policy_env(env_id, method, split="test", variation=0, **kw)
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu").save(path)
    env.close()
    return path


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    root = tmp_path_factory.mktemp("policies")
    bare = _save_policy(root / "bare" / "button_manual.zip", "TAC-ButtonPress-v1", "tac_manual")
    door = root / "run"
    door.mkdir()
    _save_policy(door / "final.zip", "TAC-DoorOpen-v1", "tac_manual")
    # the button run's metadata beside a door policy (a copied or mixed-up file)
    (door / "config.json").write_text(json.dumps({"env_id": "TAC-ButtonPress-v1", "method": "tac_manual", "seed": 0}))
    return {"bare": bare, "door_as_button": door / "final.zip"}


def _no_rollout(monkeypatch):
    def fail(*a, **k):
        raise AssertionError("a rollout started before the checks")

    monkeypatch.setattr(evaluate, "evaluate_policy", fail)


def test_bare_checkpoint_with_explicit_method_evaluates(policies):
    res = evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual",
                                      variations=1, episodes_per_variation=1))
    assert res["method"] == "tac_manual" and res["seed"] is None and len(res["results"]) == 1
    assert res["keypoints"] == "ground_truth"


def test_trace_writes_every_episodes_steps(policies, tmp_path):
    res = evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual", variations=2,
                                      episodes_per_variation=1, trace=tmp_path / "t" / "trace.jsonl"))
    lines = [json.loads(x) for x in (tmp_path / "t" / "trace.jsonl").read_text().splitlines()]
    assert [(t["variation"], t["episode"], t["success"], len(t["steps"])) for t in lines] == \
        [(r["variation"], r["episode"], r["success"], r["steps"]) for r in res["results"]]
    first = lines[0]["steps"][0]
    assert first["step"] == 0 and len(first["controllers"]) >= 1 and {"tcp_to_button", "press_fraction", "reward", "action"} <= set(first)


def test_bare_checkpoint_needs_method_and_keypoints(policies, monkeypatch):
    _no_rollout(monkeypatch)
    with pytest.raises(ValueError, match=r"has no run metadata .*pass --method \(one of \['ee_space'"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"]))
    with pytest.raises(ValueError, match=r"--method tac_keypoints also needs --keypoints"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_keypoints"))
    with pytest.raises(ValueError, match="unknown method 'ppo'"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="ppo"))
    with pytest.raises(ValueError, match="--keypoints='dino'"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_keypoints", keypoints="dino"))


def test_explicit_keypoints_on_a_bare_checkpoint_are_used(policies, monkeypatch):
    seen = {}

    def record(model, env_id, method, variations, episodes, **kw):
        seen.update(kw, method=method)
        return {"success_rate": 0.0, "results": []}

    monkeypatch.setattr(evaluate, "evaluate_policy", record)
    evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_keypoints",
                                keypoints="ground_truth", variations=1, episodes_per_variation=1))
    assert seen["method"] == "tac_keypoints" and seen["keypoints"] == "ground_truth" and seen["priority_levels"] is None


def test_policy_that_does_not_fit_the_env_is_refused_before_any_rollout(policies, monkeypatch):
    _no_rollout(monkeypatch)
    with pytest.raises(ValueError, match=r"does not fit TAC-ButtonPress-v1 with method 'tac_manual' \(priority_levels=1\): "
                                         r"the policy observes \(55,\).*env gives \(51,\).*"
                                         r"it fits TAC-DoorOpen-v1 tac_manual or tac_keypoints with priority_levels=2"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["door_as_button"]))
    # a bare button policy evaluated as ee_space: the message names what it fits
    with pytest.raises(ValueError, match=r"does not fit TAC-ButtonPress-v1 with method 'ee_space'.*"
                                         r"it fits TAC-ButtonPress-v1 tac_manual or tac_keypoints with priority_levels=1"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="ee_space"))



def test_variation_group_of_button_and_block_reaches_the_policy_envs(policies, monkeypatch):
    """--variation-group varied: the policy envs evaluate_policy builds hold the varied group's
    test variations (the button's and block's envs take it as a gym.make default), and the
    registry's defaults are back afterwards."""
    import gymnasium as gym

    from tac_maniskill.assets.variations import load_variations

    seen = {}

    def record(model, env_id, method, variations, episodes, **kw):
        env = make_policy_env(env_id, method, split="test", variation=0)
        seen.update(group=env.unwrapped.variation_group, spec=env.unwrapped.specs[0], handle_family=kw["handle_family"])
        env.close()
        return {"success_rate": 0.0, "results": []}

    monkeypatch.setattr(evaluate, "evaluate_policy", record)
    res = evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual",
                                      variation_group="varied", variations=1, episodes_per_variation=1))
    assert seen["group"] == "varied" and seen["spec"] == load_variations("button_press", "test", "varied")[0]
    assert seen["handle_family"] is None and res["variation_group"] == "varied"
    assert "variation_group" not in gym.spec("TAC-ButtonPress-v1").kwargs
    evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual",
                                variations=1, episodes_per_variation=1))
    assert seen["group"] == "default"


def test_unknown_variation_group_names_the_allowed_ones(policies, monkeypatch):
    _no_rollout(monkeypatch)
    with pytest.raises(ValueError, match=r"variation group 'curved' for TAC-BlockTumble-v1: allowed \['default', 'varied'\]"):
        evaluate.main(evaluate.Args(env_id="TAC-BlockTumble-v1", checkpoint=policies["bare"], method="tac_manual", variation_group="curved"))
    with pytest.raises(ValueError, match=r"variation group 'twisted' for TAC-DoorOpen-v1: allowed \['simple', 'complex', 'config_a', "
                                         r"'config_b', 'varied'\]"):
        evaluate.main(evaluate.Args(env_id="TAC-DoorOpen-v1", checkpoint=policies["door_as_button"], handle_family="twisted"))
    with pytest.raises(ValueError, match=r"--handle-family 'varied' is for TAC-DoorOpen-v1, not TAC-ButtonPress-v1: pass --variation-group"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual", handle_family="varied"))
    with pytest.raises(ValueError, match="name different groups"):
        evaluate.main(evaluate.Args(env_id="TAC-DoorOpen-v1", checkpoint=policies["door_as_button"], handle_family="varied",
                                    variation_group="simple"))


def test_training_variations_by_index_reach_the_episodes(policies, monkeypatch):
    import tac_maniskill.rl.evaluation as evaluation
    from tac_maniskill.assets.variations import load_variations

    made = []
    real = evaluation.make_policy_env

    def spy(**kw):
        made.append((kw["split"], kw["variation"]))
        return real(**kw)

    monkeypatch.setattr(evaluation, "make_policy_env", spy)
    res = evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual",
                                      split="train", variation_ids=(42, 7), episodes_per_variation=1))
    assert made == [("train", 42), ("train", 7)]
    assert [r["variation"] for r in res["results"]] == [42, 7] and res["split"] == "train"
    assert len(load_variations("button_press", "train")) > 42


def test_a_variation_id_outside_the_split_is_refused_before_any_rollout(policies, monkeypatch):
    _no_rollout(monkeypatch)
    with pytest.raises(ValueError, match=r"--variation-ids 15: allowed indices of TAC-ButtonPress-v1's default test split, ints in \[0, 14\]"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=policies["bare"], method="tac_manual", variation_ids=(3, 15)))
