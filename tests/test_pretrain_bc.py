"""Behaviour cloning of a scripted plan (baselines/pretrain_bc.py) and PPO started from it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import pretrain_bc
import train_ppo
from tac_maniskill.rl.checkpoints import checkpoint_metadata


def test_discounted_returns():
    g = pretrain_bc.discounted_returns(np.array([1.0, 0.0, 2.0]), 0.5)
    np.testing.assert_allclose(g, [1.0 + 0.5 * 0.0 + 0.25 * 2.0, 0.0 + 0.5 * 2.0, 2.0])


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="--episodes 0"):
        pretrain_bc.main(pretrain_bc.Args.for_task(episodes=0, out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="must end in .zip"):
        pretrain_bc.main(pretrain_bc.Args.for_task(out=tmp_path / "p.pt"))
    with pytest.raises(ValueError, match="--holdout 1.0"):
        pretrain_bc.main(pretrain_bc.Args.for_task(holdout=1.0, out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="--single-keypoint: allowed only for"):
        pretrain_bc.main(pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", single_keypoint=True, out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="--eval-keypoints='learned'"):
        pretrain_bc.main(pretrain_bc.Args.for_task(eval_keypoints="learned", out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="--two-level-plan: allowed only for"):
        pretrain_bc.main(pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", two_level_plan=True, out=tmp_path / "p.zip"))
    # demonstrations of the two plans are cached apart
    plain, two = pretrain_bc.Args.for_task(out=tmp_path / "p.zip"), pretrain_bc.Args.for_task(two_level_plan=True, out=tmp_path / "p.zip")
    assert pretrain_bc._demo_key(plain, "ground_truth", 2) != pretrain_bc._demo_key(two, "ground_truth", 2)
    with pytest.raises(ValueError, match="--robust-plan: the door's single-keypoint plan only"):
        pretrain_bc.main(pretrain_bc.Args.for_task(robust_plan=True, out=tmp_path / "p.zip"))
    single = pretrain_bc.Args.for_task(single_keypoint=True, out=tmp_path / "p.zip")
    robust = pretrain_bc.Args.for_task(single_keypoint=True, robust_plan=True, out=tmp_path / "p.zip")
    assert pretrain_bc._demo_key(single, "jittered:handle_top", 2) != pretrain_bc._demo_key(robust, "jittered:handle_top", 2)


def test_variation_ids_take_turns(tmp_path):
    """``--variation-ids``: the scripted episodes run on those train variations in turn, each
    new pass with other seeds, and the cache is keyed by them."""
    args = pretrain_bc.Args.for_task(env_id="TAC-BlockTumble-v1", single_keypoint=True, variation_ids=(24, 6, 95), seed=2,
                                     out=tmp_path / "p.zip")
    assert pretrain_bc.episode_doors(args, range(4)) == [(None, 24), (None, 6), (None, 95), (None, 24)]
    doors, seeds = pretrain_bc.demo_doors(args, range(7))
    assert doors == [(None, 24), (None, 6), (None, 95), (None, 24), (None, 6), (None, 95), (None, 24)]
    assert seeds == [26, 8, 97, 1026, 1008, 1097, 2026]
    every = pretrain_bc.Args(**{**vars(args), "variation_ids": ()})
    assert pretrain_bc.demo_doors(every, range(2)) == ([(None, 0), (None, 1)], [2, 3])
    assert json.loads(pretrain_bc._demo_key(args, "ground_truth:top_center_2", 2))["variation_ids"] == [24, 6, 95]
    assert "variation_ids" not in json.loads(pretrain_bc._demo_key(every, "ground_truth:top_center_2", 2))
    with pytest.raises(ValueError, match=r"--variation-ids 100: allowed indices of TAC-BlockTumble-v1's default train split, ints in \[0, 99\]"):
        pretrain_bc.main(pretrain_bc.Args(**{**vars(args), "variation_ids": (3, 100)}))


def test_handle_families_take_turns(tmp_path, monkeypatch):
    args = pretrain_bc.Args.for_task(handle_families=("simple", "config_a", "config_b"), out=tmp_path / "p.zip")
    assert pretrain_bc.episode_doors(args, range(7)) == [("simple", 0), ("config_a", 0), ("config_b", 0), ("simple", 1),
                                                         ("config_a", 1), ("config_b", 1), ("simple", 2)]
    assert pretrain_bc.episode_doors(args, range(300, 302), num_train=100) == [("simple", 0), ("config_a", 0)]
    assert pretrain_bc.episode_doors(pretrain_bc.Args.for_task(out=tmp_path / "p.zip"), range(2)) == [(None, 0), (None, 1)]
    # scripted demonstrations past the 100 train doors of each family wrap around with new seeds
    doors, seeds = pretrain_bc.demo_doors(pretrain_bc.Args(**{**vars(args), "seed": 3}), [0, 299, 300, 304])
    assert doors == [("simple", 0), ("config_b", 99), ("simple", 0), ("config_a", 1)]
    assert seeds == [3, 102, 1003, 1004]
    plain = pretrain_bc.Args.for_task(out=tmp_path / "p.zip")
    assert pretrain_bc._demo_key(plain, "ground_truth", 2) != pretrain_bc._demo_key(args, "ground_truth", 2)
    # under with_variation_group.py the cache is another group's: its key says so (the default's has no group)
    import gymnasium as gym

    default_key = pretrain_bc._demo_key(plain, "ground_truth", 2)
    monkeypatch.setitem(gym.spec("TAC-DoorOpen-v1").kwargs, "handle_family", "varied")
    assert json.loads(pretrain_bc._demo_key(plain, "ground_truth", 2)) == {**json.loads(default_key), "group": "varied"}
    monkeypatch.setitem(gym.spec("TAC-DoorOpen-v1").kwargs, "handle_family", "simple")
    assert pretrain_bc._demo_key(plain, "ground_truth", 2) == default_key
    with pytest.raises(ValueError, match="--handle-families 'config_c'.*allowed"):
        pretrain_bc.main(pretrain_bc.Args.for_task(handle_families=("simple", "config_c"), out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="named twice"):
        pretrain_bc.main(pretrain_bc.Args.for_task(handle_families=("simple", "simple"), out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="only for TAC-DoorOpen-v1"):
        pretrain_bc.main(pretrain_bc.Args.for_task(env_id="TAC-BlockTumble-v1", handle_families=("simple",), out=tmp_path / "p.zip"))


def test_clone_the_button_script_and_start_ppo_from_it(tmp_path, monkeypatch):
    bc = tmp_path / "bc" / "button.zip"
    args = pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", episodes=3, epochs=150, holdout=0.34, eval_variations=0, out=bc)
    out = pretrain_bc.main(args)
    assert out["demos_kept"] >= 2 and out["demo_steps"] > 20 and bc.is_file()
    assert out["heldout_steps"] > 0 and 0.0 <= out["heldout_accuracy"] <= 1.0
    # fitted: the untrained policy is near uniform over the 14 button controllers; the fit
    # roughly halves its negative log-likelihood (the plan alternates two controllers in some
    # states, which no memoryless policy copies exactly)
    from stable_baselines3 import PPO

    assert abs(out["initial_nll"] - math.log(14)) < 0.3
    assert out["final_nll"] < 0.6 * out["initial_nll"]
    assert json.loads(bc.with_suffix(".json").read_text())["demos_kept"] == out["demos_kept"]
    assert out["variation_group"] == "default" and out["handle_families"] == []  # the doors it was trained on
    # the demonstrations are cached: a second fit does not run the script again
    monkeypatch.setattr(pretrain_bc, "collect_demos", lambda *a: pytest.fail("demonstrations not reused"))
    assert pretrain_bc.main(pretrain_bc.Args(**{**vars(args), "epochs": 1}))["demo_steps"] == out["demo_steps"]
    # shipped as a policy: the zip and its record, which the policy loaders read as its metadata
    import ship

    monkeypatch.setattr(ship, "assets_dir", lambda: tmp_path / "assets")
    shipped = ship.main(ship.Clone(checkpoint=bc, name="clone"))
    assert shipped == tmp_path / "assets" / "policies" / "TAC-ButtonPress-v1_tac_keypoints_axes_clone.zip"
    assert shipped.read_bytes() == bc.read_bytes()
    assert checkpoint_metadata(shipped)["demos_kept"] == out["demos_kept"]
    assert json.loads(shipped.with_suffix(".json").read_text())["from_clone"] == str(bc)
    with pytest.raises(FileNotFoundError, match="pretrain_bc clone"):
        ship.main(ship.Clone(checkpoint=tmp_path / "missing.zip"))
    (tmp_path / "other.zip").write_bytes(b"x")
    (tmp_path / "other.json").write_text(json.dumps({"env_id": "TAC-ButtonPress-v1", "method": "ee_space"}))
    with pytest.raises(ValueError, match="not a pretrain_bc clone"):
        ship.main(ship.Clone(checkpoint=tmp_path / "other.zip"))

    # PPO from the cloned weights: evaluated before training, and the weights are the clone's
    ppo_args = dict(env_id="TAC-ButtonPress-v1", method="tac_keypoints_axes", keypoints="ground_truth", total_steps=120,
                    num_envs=1, run_dir=tmp_path / "runs", checkpoint_every=120, eval_every=120, eval_variations=1,
                    eval_sampled=False, init_from=bc, rollout_envs=1, obs_norm="none")
    seen = {}
    real_eval = train_ppo.run_eval

    def spy(model, *a, **k):
        if model.num_timesteps == 0:
            import torch

            seen["same"] = all(torch.equal(p, q) for p, q in zip(model.policy.state_dict().values(),
                                                                  PPO.load(bc, device="cpu").policy.state_dict().values()))
        return real_eval(model, *a, **k)

    monkeypatch.setattr(train_ppo, "run_eval", spy)
    run = train_ppo.main(train_ppo.Args.for_task(**ppo_args))
    evals = json.loads((run / "eval.json").read_text())
    assert seen["same"] and [e["env_steps"] for e in evals] == [0, 120]
    assert json.loads((run / "config.json").read_text())["init_from"] == str(bc)
    # another method's spaces are refused, naming what differs
    with pytest.raises(ValueError, match="action_space"):
        train_ppo.main(train_ppo.Args.for_task(**{**ppo_args, "method": "ee_space"}))
    with pytest.raises(FileNotFoundError, match="--init-from"):
        train_ppo.main(train_ppo.Args.for_task(**{**ppo_args, "init_from": tmp_path / "missing.zip", "force": True}))


def test_dagger_labels_the_clones_own_states(tmp_path, monkeypatch):
    """DAgger: the clone acts, the script labels each visited state; the refit sees both."""
    seen = []
    real = pretrain_bc.labelled_episodes

    def spy(*a, **k):
        out = real(*a, **k)
        seen.append((k.get("actor") is not None, out))
        return out

    monkeypatch.setattr(pretrain_bc, "labelled_episodes", spy)
    out = pretrain_bc.main(pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", episodes=2, epochs=20, dagger_rounds=1, dagger_episodes=2,
                                            eval_variations=0, out=tmp_path / "d.zip"))
    assert [actor for actor, _ in seen] == [False, True]
    script_part, dagger_part = seen[0][1], seen[1][1]
    assert len(dagger_part["records"]) == 2  # failures are kept too: their labels matter most
    assert [r["variation"] for r in dagger_part["records"]] == [2, 3]  # after the demonstrations' variations
    assert dagger_part["episode"].min() == script_part["episode"].max() + 1
    (r1,) = out["dagger"]
    assert r1["labelled_steps"] == len(script_part["actions"]) + len(dagger_part["actions"])
    assert 0.0 <= r1["policy_success"] <= 1.0 and out["demo_steps"] == len(script_part["actions"])


def test_policy_episodes_are_labelled_with_the_policys_own_choices(tmp_path, monkeypatch):
    """--policy-episodes: the plan's episodes on --variation-ids, a policy's greedy ones on the
    other train variations, labelled with what that policy chose, in one fit; cached, so a rerun
    does not play them again."""
    from pathlib import Path

    policy = Path(__file__).resolve().parents[1] / "assets/policies/TAC-ButtonPress-v1_tac_keypoints_axes.zip"
    seen = []
    real, real_doors = pretrain_bc.labelled_episodes, pretrain_bc.policy_episode_doors

    def spy(args, keypoints, levels, doors, desc, **k):
        out = real(args, keypoints, levels, list(doors), desc, **k)
        seen.append((k.get("label_with_actor", False), list(doors), k.get("seeds"), k.get("actor"), out))
        return out

    def two_doors(args):  # two of the policy's 2 x 98 episodes keep the test short
        doors, seeds = real_doors(args)
        return doors[:2], seeds[:2]

    monkeypatch.setattr(pretrain_bc, "labelled_episodes", spy)
    monkeypatch.setattr(pretrain_bc, "policy_episode_doors", two_doors)
    args = pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", episodes=2, epochs=20, eval_variations=0, variation_ids=(5, 7),
                                     policy_episodes=policy, policy_passes=2, out=tmp_path / "mixed.zip")
    out = pretrain_bc.main(args)
    (plan_part, policy_part) = seen
    assert not plan_part[0] and plan_part[1] == [(None, 5), (None, 7)]
    labelled, doors, seeds, actor, part = policy_part
    assert labelled and doors == [(None, 0), (None, 1)] and seeds == [500, 501]  # outside --variation-ids, seeds apart from the plan's
    assert len(part["records"]) == 2
    assert all(r["policy"] for r in part["records"]) and out["plan_success_per_family"]["default"] == plan_part[4]["records"][0]["success"] * 0.5 + plan_part[4]["records"][1]["success"] * 0.5
    assert "obs" in part, "the shipped button policy presses the button"
    np.testing.assert_array_equal(np.stack([np.asarray(actor(o[None])).reshape(part["actions"].shape[1:]) for o in part["obs"]]), part["actions"])
    assert part["episode"].min() == plan_part[4]["episode"].max() + 1
    assert out["policy_episodes"] == {"kept": len(np.unique(part["episode"])), "tried": 2, "steps": len(part["actions"])}
    seen.clear()
    again = pretrain_bc.main(args)
    assert seen == [] and again["policy_episodes"] == out["policy_episodes"]  # both parts from their caches
    with pytest.raises(FileNotFoundError, match="--policy-episodes"):
        pretrain_bc.main(pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", variation_ids=(0,), policy_episodes=tmp_path / "none.zip",
                                                   out=tmp_path / "p.zip"))
    with pytest.raises(ValueError, match="--policy-families / --policy-sampled: .*give --policy-episodes"):
        pretrain_bc.main(pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", policy_sampled=True, out=tmp_path / "p.zip"))


def test_policy_episode_doors_cover_the_families_and_passes():
    """Without --variation-ids the policy plays every train door of each --policy-families family,
    the families in turn per variation, every pass with new seeds."""
    args = pretrain_bc.Args.for_task(env_id="TAC-DoorOpen-v1", policy_episodes=Path("p.zip"), policy_passes=2,
                                     handle_families=("simple", "config_a", "config_b"), policy_families=("config_a", "config_b"))
    doors, seeds = pretrain_bc.policy_episode_doors(args)
    assert len(doors) == 2 * 2 * 100 and doors[:3] == [("config_a", 0), ("config_b", 0), ("config_a", 1)]
    assert seeds[:3] == [500, 500, 501] and doors[200] == ("config_a", 0) and seeds[200] == 1500
    args = pretrain_bc.Args.for_task(env_id="TAC-DoorOpen-v1", policy_episodes=Path("p.zip"), variation_ids=(0, 2),
                                     handle_families=("config_b",))
    doors, _ = pretrain_bc.policy_episode_doors(args)
    assert len(doors) == 98 and doors[:2] == [("config_b", 1), ("config_b", 3)]
    with pytest.raises(ValueError, match="config_z"):
        pretrain_bc._check(pretrain_bc.Args.for_task(env_id="TAC-DoorOpen-v1", policy_families=("config_z",)))


def test_the_fit_can_start_from_a_policys_weights(tmp_path):
    """--init-from: the fit starts from that policy's weights (a vanishing step keeps them), and a
    policy of other spaces is refused, naming the flag."""
    import torch
    from pathlib import Path
    from stable_baselines3 import PPO

    policies = Path(__file__).resolve().parents[1] / "assets/policies"
    src = policies / "TAC-ButtonPress-v1_tac_keypoints_axes.zip"
    kw = dict(env_id="TAC-ButtonPress-v1", episodes=2, epochs=1, eval_variations=0, learning_rate=1e-12)
    pretrain_bc.main(pretrain_bc.Args.for_task(**kw, init_from=src, out=tmp_path / "warm.zip"))
    pretrain_bc.main(pretrain_bc.Args.for_task(**kw, out=tmp_path / "fresh.zip"))
    want = PPO.load(src, device="cpu").policy.state_dict()
    for name, model in (("warm", True), ("fresh", False)):
        got = PPO.load(tmp_path / f"{name}.zip", device="cpu").policy.state_dict()
        same = all(torch.allclose(got[k], want[k], atol=1e-6) for k in want)
        assert same == model, name
    with pytest.raises(ValueError, match="--init-from .*TAC-BlockTumble-v1.*: its action_space"):
        pretrain_bc.main(pretrain_bc.Args.for_task(**kw, init_from=policies / "TAC-BlockTumble-v1_tac_keypoints_axes.zip", out=tmp_path / "bad.zip"))
    with pytest.raises(FileNotFoundError, match="--init-from"):
        pretrain_bc.main(pretrain_bc.Args.for_task(**kw, init_from=tmp_path / "none.zip", out=tmp_path / "bad.zip"))


def test_a_longer_collection_extends_the_cached_demonstrations(tmp_path, monkeypatch):
    """--episodes grown: only the new episodes run, and the cache equals a fresh collection."""
    short = pretrain_bc.Args.for_task(env_id="TAC-ButtonPress-v1", episodes=2, epochs=1, holdout=0.5, eval_variations=0,
                                      out=tmp_path / "grow.zip")
    pretrain_bc.main(short)
    asked = []
    real = pretrain_bc.labelled_episodes

    def spy(args, keypoints, levels, doors, *a, **k):
        asked.append(list(doors))
        return real(args, keypoints, levels, doors, *a, **k)

    monkeypatch.setattr(pretrain_bc, "labelled_episodes", spy)
    grown = pretrain_bc.main(pretrain_bc.Args(**{**vars(short), "episodes": 4}))
    assert asked == [[(None, 2), (None, 3)]]
    # a collection killed between two cache writes continues from the last one
    monkeypatch.setattr(pretrain_bc, "CACHE_CHUNK", 1)
    killed = pretrain_bc.Args(**{**vars(short), "episodes": 4, "out": tmp_path / "killed.zip"})
    (tmp_path / "killed.demos.npz").write_bytes((tmp_path / "grow.demos.npz").read_bytes())
    asked.clear()

    def die_on_the_second(args, keypoints, levels, doors, *a, **k):
        if asked:
            raise KeyboardInterrupt
        return spy(args, keypoints, levels, doors, *a, **k)

    monkeypatch.setattr(pretrain_bc, "labelled_episodes", die_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        pretrain_bc.load_or_collect(pretrain_bc.Args(**{**vars(killed), "episodes": 6}), "ground_truth", short.priority_levels)
    assert json.loads(str(np.load(tmp_path / "killed.demos.npz")["key"]))["episodes"] == 5
    monkeypatch.setattr(pretrain_bc, "labelled_episodes", spy)
    asked.clear()
    pretrain_bc.load_or_collect(pretrain_bc.Args(**{**vars(killed), "episodes": 6}), "ground_truth", short.priority_levels)
    assert asked == [[(None, 5)]]
    fresh = pretrain_bc.main(pretrain_bc.Args(**{**vars(short), "episodes": 4, "out": tmp_path / "fresh.zip"}))
    assert grown["demos_kept"] == fresh["demos_kept"] and grown["demo_steps"] == fresh["demo_steps"]
    a, b = (np.load(tmp_path / f"{n}.demos.npz") for n in ("grow", "fresh"))
    assert str(a["key"]) == str(b["key"]) and str(a["records"]) == str(b["records"])
    for k in ("obs", "actions", "returns", "episode"):
        np.testing.assert_array_equal(a[k], b[k])


def test_the_heldout_draw_keeps_every_door_on_one_side():
    from tac_maniskill.rl.ppo_with_demos import heldout_steps

    episode = np.repeat(np.arange(40), 3)  # 40 kept episodes of 3 steps
    plain = heldout_steps(episode, 0, 0.3)
    assert 0 < plain.sum() < len(plain)
    first_pass = [{"variation": v, "success": True} for v in range(40)]
    assert np.array_equal(heldout_steps(episode, 0, 0.3, first_pass), plain)  # no door repeats: the episode-number draw
    failed = [{"variation": 99, "success": False}]  # a failed episode was not kept: it takes no number
    assert np.array_equal(heldout_steps(episode, 0, 0.3, failed + first_pass), plain)
    laps = [{"variation": e % 20, "handle_family": "config_a", "success": True} for e in range(40)]  # two passes over 20 doors
    held = heldout_steps(episode, 0, 0.3, laps).reshape(40, 3)[:, 0]
    assert np.array_equal(held[:20], held[20:]) and 0 < held.sum() < 40
    dagger = first_pass[:20] + [{"variation": e, "success": False, "kept": True, "dagger": True} for e in range(20)]
    held = heldout_steps(episode, 0, 0.3, dagger).reshape(40, 3)[:, 0]
    assert np.array_equal(held, plain.reshape(40, 3)[:, 0])  # DAgger's episodes drawn on their own, as before
    with pytest.raises(ValueError, match="39 kept episodes in the records for 40"):
        heldout_steps(episode, 0, 0.3, first_pass[:39])


def test_plan_success_per_family_counts_first_attempts_only():
    records = [{"variation": 0, "success": True, "handle_family": "config_a"}, {"variation": 1, "success": False, "handle_family": "config_a"},
               {"variation": 0, "success": True}, {"variation": 2, "success": False, "handle_family": "config_a", "dagger": True}]
    assert pretrain_bc.plan_success_per_family(records, "simple") == {"config_a": 0.5, "simple": 1.0}
