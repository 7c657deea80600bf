"""REINFORCE for ψθ: the loss and baselines, the learned keypoint provider in a real scene, and
the trainer end to end (bad input, a short run, kill-free resume, evaluation)."""

from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.assets.variations import load_variations
from tac_maniskill.keypoints.geometry import project, world_to_camera
from tac_maniskill.reinforce.keypoint_net import GRID, KeypointNet
from tac_maniskill.reinforce.learned_provider import LearnedKeypoints
from tac_maniskill.reinforce.reinforce import ReturnBaseline, log_prob, make_optimizer, reinforce_loss
from tac_maniskill.rl.envs import make_policy_env

import evaluate_keypoints
import report_reinforce
import train_keypoints_reinforce as T
import train_ppo


def test_log_prob_sums_over_keypoints():
    logits = torch.zeros(2, 3, GRID, GRID)
    cells = torch.zeros(2, 3, dtype=torch.long)
    torch.testing.assert_close(log_prob(logits, cells), torch.full((2,), 3 * -torch.log(torch.tensor(1024.0))))


def test_choice_spread_of_uniform_and_peaked_choices():
    from tac_maniskill.reinforce.reinforce import choice_spread

    logits = torch.full((2, 1, GRID * GRID), float("-inf"))
    logits[0, 0, :4] = 0.0  # uniform over 4 allowed cells
    logits[1, 0, :] = 0.0
    logits[1, 0, 7] = 50.0  # nearly all mass on one of 1024
    out = choice_spread(logits)
    assert torch.allclose(out["entropy"][0], torch.tensor(4.0).log()) and torch.allclose(out["max_entropy"][0], torch.tensor(4.0).log())
    assert out["p_max"][0] == pytest.approx(0.25)
    assert out["entropy"][1] < 1e-6 and out["max_entropy"][1] == pytest.approx(float(torch.tensor(1024.0).log()))
    assert out["p_max"][1] == pytest.approx(1.0)
    assert torch.isfinite(out["entropy"]).all()


def test_gradient_step_favours_cells_that_beat_the_baseline():
    torch.manual_seed(0)
    logits = torch.zeros(4, 1, GRID, GRID, requires_grad=True)
    cells = torch.tensor([[10], [10], [500], [500]])
    returns = torch.tensor([5.0, 5.0, -5.0, -5.0])
    loss = reinforce_loss(logits, cells, returns, ReturnBaseline("batch")(returns))
    loss.backward()
    with torch.no_grad():
        new = logits - 1.0 * logits.grad
    p = new.flatten(2).softmax(-1)
    assert (p[:, 0, 10] > 1 / 1024).all() and (p[:, 0, 500] < 1 / 1024).all()


def test_baselines():
    r = torch.tensor([1.0, 2.0, 3.0])
    torch.testing.assert_close(ReturnBaseline("batch")(r), torch.tensor([2.5, 2.0, 1.5]))  # leave-one-out
    assert ReturnBaseline("none")(r).abs().sum() == 0
    ema = ReturnBaseline("ema", beta=0.5)
    torch.testing.assert_close(ema(r), torch.full((3,), 2.0))  # first iteration: its own mean
    torch.testing.assert_close(ema(torch.tensor([4.0, 4.0, 4.0])), torch.full((3,), 2.0))  # then the past
    assert ema.value == pytest.approx(3.0)
    with pytest.raises(ValueError, match="allowed"):
        ReturnBaseline("median")
    with pytest.raises(ValueError, match="at least 2"):
        ReturnBaseline("batch")(torch.tensor([1.0]))
    with pytest.raises(ValueError, match="one per image"):
        reinforce_loss(torch.zeros(2, 1, GRID, GRID), torch.zeros(2, 1, dtype=torch.long), torch.zeros(3), 0.0)


def test_paper_schedule():
    net = KeypointNet()
    opt, sched = make_optimizer(net)
    lrs = []
    for _ in range(1001):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(1e-3) and lrs[200] == pytest.approx(3e-4) and lrs[1000] == pytest.approx(9e-5)


def test_learned_provider_lifts_the_chosen_cell_onto_the_object():
    env = gym.make("TAC-BlockTumble-v1", obs_mode="state", split="test", variation=0)
    env.reset(seed=0)
    net = KeypointNet()
    provider = LearnedKeypoints(net, mode="greedy")
    u = env.unwrapped
    pts = provider(u)
    assert pts.shape == (1, 1, 3) and torch.isfinite(pts).all()
    s = provider.last
    assert s.rgb.shape == (1, 128, 128, 3) and s.rgb.dtype == torch.uint8 and s.mask.any()
    # force the network's choice onto an object pixel's cell: the lift lands on the block
    v, c = torch.nonzero(s.mask[0])[len(torch.nonzero(s.mask[0])) // 2].tolist()
    cell = (v // 4) * GRID + (c // 4)
    provider.choose = lambda rgb: torch.tensor([[cell]])
    pts = provider(u)
    assert bool(provider.last.on_object[0, 0])
    block_centre = u.block.pose.p[0]
    assert (pts[0, 0] - block_centre).norm() < 0.15  # on the block (sides <= 16 cm)
    # the camera kept with the sample projects the lifted point back into its cell (what the overlays draw with)
    uv, z = project(world_to_camera(provider.last.points[0], provider.last.E[0]), provider.last.K[0])
    assert z[0] > 0 and int(uv[0, 0] // 4) == c // 4 and int(uv[0, 1] // 4) == v // 4
    # with truth, the ground-truth keypoint of that name at the moment of the choice comes along
    named = LearnedKeypoints(net, mode="greedy", truth=["top_center_2"])
    named.choose = provider.choose
    named(u)
    k = list(u.keypoint_names).index("top_center_2")
    assert torch.allclose(named.last.truth[0, 0], u.semantic_keypoints()[0, k].cpu())
    with pytest.raises(ValueError, match="not among this env's keypoints"):
        LearnedKeypoints(net, truth=["handle_top"])(u)
    with pytest.raises(ValueError, match="one semantic keypoint name per ψθ output"):
        LearnedKeypoints(net, truth=["top_center_2", "top_center_1"])
    torch.manual_seed(1)
    net = KeypointNet()
    draws = [LearnedKeypoints(net, mode="sample", generator=torch.Generator().manual_seed(s)) for s in (0, 0, 1)]
    cells = []
    for d in draws:
        d(u)
        cells.append(int(d.last.cells[0, 0]))
    assert cells[0] == cells[1]  # same generator seed, same sample
    with pytest.raises(ValueError, match="mode='best'"):
        LearnedKeypoints(KeypointNet(), mode="best")
    env.close()


@pytest.fixture(scope="module")
def single_keypoint_policy(tmp_path_factory):
    """A (barely trained) single-keypoint block policy: enough to drive the REINFORCE loop."""
    run_dir = tmp_path_factory.mktemp("ppo")
    out = train_ppo.main(train_ppo.Args.for_task(env_id="TAC-BlockTumble-v1", method="tac_keypoints_axes", keypoints="ground_truth:top_center_2",
                                        total_steps=120, num_envs=1, run_dir=run_dir, checkpoint_every=120, eval_every=120,
                                        eval_variations=1, rollout_envs=1))
    return out / "final.zip"


def test_trainer_refuses_bad_input(tmp_path, single_keypoint_policy):
    with pytest.raises(ValueError, match="unknown env id"):
        T.main(T.Args(env_id="TAC-Juggle-v1", policy=single_keypoint_policy, run_dir=tmp_path))
    with pytest.raises(ValueError, match="was trained on TAC-BlockTumble-v1"):
        T.main(T.Args(env_id="TAC-DoorOpen-v1", policy=single_keypoint_policy, run_dir=tmp_path))
    with pytest.raises(ValueError, match="handle_family is only for"):
        T.main(T.Args(env_id="TAC-BlockTumble-v1", handle_family="config_a", policy=single_keypoint_policy, run_dir=tmp_path))
    with pytest.raises(ValueError, match="episodes_per_iteration=1"):
        T.main(T.Args(env_id="TAC-BlockTumble-v1", policy=single_keypoint_policy, run_dir=tmp_path, episodes_per_iteration=1))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        T.main(T.Args(env_id="TAC-BlockTumble-v1", policy=tmp_path / "none.zip", run_dir=tmp_path))


def test_trainer_runs_resumes_and_evaluates(tmp_path, single_keypoint_policy, monkeypatch):
    kw = dict(env_id="TAC-BlockTumble-v1", policy=single_keypoint_policy, run_dir=tmp_path, episodes_per_iteration=2,
              eval_every=2, eval_variations=1, threads=1, workers=0, object_cells=True)
    # a run stopped after one iteration (as if killed) ...
    with pytest.raises(KeyboardInterrupt):
        real = T.train_iteration
        calls = {"n": 0}

        def stop_after_one_iteration(*a, **k):
            calls["n"] += 1
            if calls["n"] > 1:
                raise KeyboardInterrupt
            return real(*a, **k)

        T.train_iteration = stop_after_one_iteration
        try:
            T.main(T.Args(iterations=2, **kw))
        finally:
            T.train_iteration = real
    out = T.run_path(T.Args(**kw))
    state = json.loads((out / "state.json").read_text())
    assert state["iteration"] == 1 and not state["finished"] and len(state["history"]) == 1
    with pytest.raises(FileExistsError, match="unfinished run"):
        T.main(T.Args(iterations=2, **kw))
    # a resume point is taken on only by a ψθ of its own architecture
    plain = T.run_path(T.Args(decoder_norm=False, **kw))
    assert plain != out and plain.parent.name.endswith("-relu_decoder")
    plain.parent.mkdir(parents=True)
    out.rename(plain)
    with pytest.raises(ValueError, match="decoder_norm=True; resume it with the same setting"):
        T.main(T.Args(iterations=2, resume=True, decoder_norm=False, **kw))
    plain.rename(out)
    # killed after its episode log got a line its checkpoint did not: the resumed run redoes it once
    log = out / "episodes.jsonl"
    with log.open("a") as f:
        f.write(json.dumps({"iteration": 2, **{k: [None] for k in T.EPISODE_COLUMNS}}) + "\n")
    # ... resumes from its checkpoint and finishes
    T.main(T.Args(iterations=2, resume=True, **kw))
    state = json.loads((out / "state.json").read_text())
    assert state["finished"] and [h["iteration"] for h in state["history"]] == [1, 2]
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert [line["iteration"] for line in lines] == [1, 2]
    n_train = len(load_variations("block_tumble", "train"))
    for line in lines:  # each training episode: its train variation, cell, point on the block (its frame) and outcome
        assert set(line) == {"iteration", *T.EPISODE_COLUMNS} and len(line["cell"]) == 2
        assert all(0 <= v < n_train for v in line["variation"]) and all(isinstance(x, bool) for x in line["success"])
        assert all(0 <= c < 1024 for c in line["cell"]) and all(s >= 1 for s in line["steps"])
        assert all(line["on_object"])  # object cells only
        for v, p in zip(line["variation"], line["point_object"]):  # on the block: within its half sizes (+ a pixel's slack)
            half = np.asarray(load_variations("block_tumble", "train")[v].size) / 2
            assert np.all(np.abs(p) <= half + 0.01), (v, p, half)
    for h in state["history"]:  # what the learner saw: ψθ's spread over the object's cells and its step
        assert 0.0 <= h["entropy"] <= h["max_entropy"] + 1e-6 and 0.0 < h["p_max"] <= 1.0 and 0.0 <= h["grad_norm"] < float("inf")
    assert state["evals"][-1]["iteration"] == 2
    for png in ("curve.png", "keypoints.png"):
        assert (out / png).stat().st_size > 1000
    final = json.loads((out / "final.json").read_text())
    assert 0.0 <= final["eval"]["success_rate"] <= 1.0
    res = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", keypoint_net=out / "final.pt", variations=1,
                                                          out=tmp_path / "e.json", overlay=tmp_path / "overlay.png"))
    assert res["source"] == "learned" and res["keypoint"] == "top_center_2"
    assert (tmp_path / "overlay.png").stat().st_size > 1000 and 0.0 <= res["results"][0]["distance_m"] < 0.3  # on the block
    assert final["eval"]["results"][0]["distance_m"] == res["results"][0]["distance_m"]  # the run's own final evaluation measured it too
    assert json.loads((tmp_path / "e.json").read_text())["success_rate"] == res["success_rate"]
    with pytest.raises(ValueError, match="--overlay draws ψθ's choices: it needs --source learned"):
        evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", source="ground_truth", policy=single_keypoint_policy,
                                                        overlay=tmp_path / "o.png"))
    with pytest.raises(ValueError, match="was trained for env_id"):
        evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-DoorOpen-v1", keypoint_net=out / "final.pt", variations=1))
    # the run's resume point (the same weights at the end) evaluates the same, its settings read from the run's state.json
    latest = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", keypoint_net=out / "checkpoints" / "latest.pt",
                                                             variations=1))
    assert latest["results"] == res["results"] and latest["policy"] == res["policy"]
    loose = tmp_path / "loose" / "ck" / "latest.pt"
    loose.parent.mkdir(parents=True)
    shutil.copy(out / "checkpoints" / "latest.pt", loose)
    with pytest.raises(ValueError, match="names no frozen policy"):
        evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", keypoint_net=loose, variations=1))
    # ψθ as evaluated at iteration 2 is kept (float16, with its settings) and ships as it is, evaluated as shipped
    kept = torch.load(out / "eval_checkpoints" / "it0002.pt", weights_only=False)
    final_net = torch.load(out / "final.pt", weights_only=False)["net"]
    assert kept["iterations"] == 2 and kept["env_id"] == "TAC-BlockTumble-v1" and kept["policy"] == str(single_keypoint_policy)
    assert kept["net"].keys() == final_net.keys()
    assert all(v.dtype == torch.float16 and torch.equal(v, final_net[k].half()) for k, v in kept["net"].items())
    import ship

    monkeypatch.setattr(ship, "assets_dir", lambda: tmp_path / "shipped")
    with pytest.raises(FileNotFoundError, match=r"--iteration 1 needs .*eval_checkpoints/it0001.pt \(kept: it0002.pt\)"):
        ship.main(ship.KeypointNet(run=out, policy=single_keypoint_policy, iteration=1))
    with pytest.raises(ValueError, match="name two checkpoints"):
        ship.main(ship.KeypointNet(run=out, policy=single_keypoint_policy, iteration=2, resume_point=True))
    dest = ship.main(ship.KeypointNet(run=out, policy=single_keypoint_policy, iteration=2, variations=1, episodes_per_variation=1))
    record = json.loads(dest.with_suffix(".json").read_text())
    assert record["iterations"] == 2 and not record["unfinished"] and record["held_out_episodes"] == 1
    assert record["held_out_success"] == json.loads((dest.parent / record["evaluation"]).read_text())["success_rate"]
    assert "ik_retry" not in record and not json.loads((dest.parent / record["evaluation"]).read_text())["ik_retry"]
    # shipped to go with the arm's IK retry: the checkpoint carries it, and its evaluation (and a later one) use it
    dest = ship.main(ship.KeypointNet(run=out, policy=single_keypoint_policy, iteration=2, variations=1, episodes_per_variation=1,
                                      ik_retry=True))
    record = json.loads(dest.with_suffix(".json").read_text())
    assert record["ik_retry"] and torch.load(dest, weights_only=False)["ik_retry"]
    assert json.loads((dest.parent / record["evaluation"]).read_text())["ik_retry"]
    again = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", keypoint_net=dest, variations=1))
    assert again["ik_retry"] and again["success_rate"] == record["held_out_success"]
    gt = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", source="ground_truth",
                                                         policy=single_keypoint_policy, variations=1))
    assert gt["source"] == "ground_truth" and len(gt["results"]) == 1
    gt2 = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", source="ground_truth",
                                                          policy=single_keypoint_policy, variations=1, episodes_per_variation=2))
    assert [(r["variation"], r["episode"]) for r in gt2["results"]] == [(0, 0), (0, 1)]
    assert gt2["results"][0] == {**gt["results"][0], "episode": 0}  # the first episode is the one-episode evaluation's
    with pytest.raises(ValueError, match="episodes_per_variation=0"):
        evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", source="ground_truth",
                                                        policy=single_keypoint_policy, episodes_per_variation=0))
    case = out.parent.name  # TAC-BlockTumble-v1-object_cells
    stale = tmp_path / "report" / "runs" / case / "seed7.json"  # from a run since moved away
    stale.parent.mkdir(parents=True)
    stale.write_text("{}")
    other = {"seeds": 3, "final_eval": {"mean": 0.5, "std": 0.1, "per_seed": {}}}  # a case committed earlier, its runs not here
    (tmp_path / "report" / "summary.json").write_text(json.dumps({"TAC-DoorOpen-v1-config_a": other}))
    summary = report_reinforce.main(report_reinforce.Args(run_dir=tmp_path, out=tmp_path / "report"))
    assert not stale.exists() and (stale.parent / "seed0.json").exists()
    assert summary["TAC-DoorOpen-v1-config_a"] == other
    s = summary[case]
    assert s["seeds"] == 1 and s["final_eval"]["per_seed"][0]["finished"]
    assert s["final_eval"]["mean"] == final["eval"]["success_rate"]
    assert (tmp_path / "report" / f"curves_{case}.png").stat().st_size > 1000
    land = s["landscape"]  # from the run's episodes.jsonl: its 2 × 2 training episodes
    assert land["reference"] == "top_center_2" and land["episodes"] == 4 and sum(b["episodes"] for b in land["by_distance"]) == 4
    assert [i for i, _ in land["mean_distance_by_iteration"][0]] == [1, 2]
    held = land["held_out"][0]  # the evaluation at iteration 2: its greedy keypoint on the held-out block
    assert [h["iteration"] for h in held] == [2] and held[0]["success"] == final["eval"]["success_rate"] and held[0]["mean_distance_m"] < 0.2
    assert (tmp_path / "report" / f"landscape_{case}.png").stat().st_size > 1000


def test_keypoint_landscape_bins_success_by_the_distance_from_the_policys_own_keypoint():
    state = {"config": {"env_id": "TAC-DoorOpen-v1", "handle_family": "config_a"}, "policy_meta": {"keypoints": "jittered:handle_top"}}
    ref = report_reinforce.reference_points(state, [3, 7])
    door = load_variations("door_open", "train", "config_a")
    from tac_maniskill import assets

    assert np.allclose(ref[7], assets.generate(door[7]).keypoints["handle_top"][1]) and not np.allclose(ref[3], ref[7])
    lines = [{"iteration": 1, "variation": [3, 7, 7], "success": [True, True, False],
              "point_object": [list(ref[3] + [0.0, 0.01, 0.0]), list(ref[7] + [0.0, 0.0, -0.03]), list(ref[7] + [0.0, 0.09, 0.0])]},
             {"iteration": 2, "variation": [3], "success": [False], "point_object": [list(ref[3] + [0.05, 0.0, 0.0])]}]
    land = report_reinforce.keypoint_landscape({0: (state, lines)})
    assert land["reference"] == "handle_top" and land["episodes"] == 4 and land["success"] == 0.5
    assert [(b["from_m"], b["to_m"], b["episodes"], b["success"]) for b in land["by_distance"]] == [
        (0.0, 0.02, 1, 1.0), (0.02, 0.04, 1, 1.0), (0.04, 0.06, 1, 0.0), (0.08, 0.12, 1, 0.0)]
    assert land["mean_distance_by_iteration"][0] == [[1, round((0.01 + 0.03 + 0.09) / 3, 4)], [2, 0.05]]
    assert land["held_out"] == {}  # no evaluation recorded its keypoints
    test_ref = report_reinforce.reference_points(state, [2], split="test")[2]
    evals = [{"iteration": 25, "success_rate": 0.5, "results": [
        {"variation": 2, "success": True, "point_object": list(test_ref + [0.0, 0.01, 0.0])},
        {"variation": 2, "success": False, "point_object": list(test_ref + [0.0, 0.05, 0.0])}]}]
    land = report_reinforce.keypoint_landscape({0: ({**state, "evals": evals}, lines)})
    assert land["held_out"] == {0: [{"iteration": 25, "success": 0.5, "mean_distance_m": 0.03, "within_2cm": 0.5}]}
    assert report_reinforce.keypoint_landscape({0: (state, [])}) is None
    with pytest.raises(ValueError, match="keypoint 'top_center_2' is none of this task's"):
        report_reinforce.reference_points({**state, "policy_meta": {"keypoints": "ground_truth:top_center_2"}}, [3])


def test_stop_at_ends_an_invocation_resumably_even_across_a_fresh_clone(tmp_path, single_keypoint_policy, monkeypatch):
    import shutil

    import run_archive

    runs, store = tmp_path / "runs", tmp_path / "store"
    kw = dict(env_id="TAC-BlockTumble-v1", policy=single_keypoint_policy, run_dir=runs / "reinforce_frozen", episodes_per_iteration=2,
              eval_every=10, eval_variations=1, threads=1, workers=0, iterations=3, checkpoint_every=5)
    for bad in (0, 4):
        with pytest.raises(ValueError, match=f"stop_at={bad}: allowed an iteration in \\[1, iterations=3\\]"):
            T.main(T.Args(stop_at=bad, **kw))
    out = T.main(T.Args(stop_at=1, **kw))
    state = json.loads((out / "state.json").read_text())
    assert state["iteration"] == 1 and not state["finished"] and not (out / "final.pt").exists()
    full = torch.load(out / "checkpoints" / "latest.pt", weights_only=False)
    assert full["iteration"] == 1  # checkpointed at the stop
    T.main(T.Args(stop_at=1, resume=True, **kw))  # already there: nothing runs
    assert json.loads((out / "state.json").read_text())["iteration"] == 1

    # the run carried to a fresh clone: saved as its half-width copy, runs/ deleted, restored
    rel = out.relative_to(runs)
    saved = run_archive.save(runs, store)["saved"]
    assert len(saved) == 1 and saved[0].startswith(f"{rel} at 1 (")
    assert (store / rel / "checkpoints" / "latest.carry.pt").stat().st_size <= run_archive.MAX_FILE_BYTES
    assert run_archive.MAX_FILE_BYTES < (out / "checkpoints" / "latest.pt").stat().st_size
    assert not (store / rel / "checkpoints" / "latest.pt").exists()
    shutil.rmtree(runs)
    assert run_archive.restore(store, runs)["restored"] == [f"{rel} at 1"]
    back = torch.load(out / "checkpoints" / "latest.pt", weights_only=False)
    assert back["iteration"] == 1 and back["sched"] == full["sched"] and back["baseline"] == full["baseline"]
    for k, v in full["net"].items():
        assert back["net"][k].dtype == v.dtype and torch.allclose(back["net"][k], v, rtol=1e-3, atol=1e-5), k
    assert all(float(back["opt"]["state"][i]["step"]) == float(s["step"]) for i, s in full["opt"]["state"].items())
    T.main(T.Args(stop_at=2, resume=True, **kw))
    state = json.loads((out / "state.json").read_text())
    assert [h["iteration"] for h in state["history"]] == [1, 2] and not state["finished"]
    # the episode log came along, and goes on
    assert [json.loads(line)["iteration"] for line in (out / "episodes.jsonl").read_text().splitlines()] == [1, 2]

    # the unfinished run's resume point shipped: evaluated as shipped, and it re-evaluates to that number
    import ship

    monkeypatch.setattr(ship, "assets_dir", lambda: tmp_path / "assets")
    with pytest.raises(ValueError, match="not a finished run"):
        ship.main(ship.KeypointNet(run=out, policy=single_keypoint_policy))
    with pytest.raises(FileNotFoundError, match="needs a REINFORCE run's state.json and checkpoints/latest.pt"):
        ship.main(ship.KeypointNet(run=tmp_path / "nothing", policy=single_keypoint_policy, resume_point=True))
    dest = ship.main(ship.KeypointNet(run=out, policy=single_keypoint_policy, resume_point=True, variations=1, episodes_per_variation=2))
    record = json.loads(dest.with_suffix(".json").read_text())
    assert dest.name == "TAC-BlockTumble-v1.pt" and record["iterations"] == 2 and record["of_iterations"] == 3 and record["unfinished"]
    assert record["held_out_episodes"] == 2 and record["policy"] == str(single_keypoint_policy)
    assert all(v.dtype == torch.float16 for v in torch.load(dest, weights_only=False)["net"].values())
    again = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", keypoint_net=dest, variations=1, episodes_per_variation=2))
    assert again["success_rate"] == record["held_out_success"]
    assert again["results"] == json.loads((dest.parent / record["evaluation"]).read_text())["results"]


def test_an_off_object_cell_targets_what_the_cell_sees_not_the_object():
    env = gym.make("TAC-BlockTumble-v1", obs_mode="state", split="test", variation=0)
    env.reset(seed=0)
    u = env.unwrapped
    provider = LearnedKeypoints(KeypointNet(), mode="greedy")
    provider(u)
    mask = provider.last.mask[0]
    cell_mask = mask.reshape(GRID, 4, GRID, 4).any(3).any(1).flatten()
    off = int(torch.nonzero(~cell_mask)[0])  # a cell with no block pixel (top-left: table or wall)
    provider.choose = lambda rgb: torch.tensor([[off]])
    pts = provider(u)
    assert not bool(provider.last.on_object[0, 0]) and torch.isfinite(pts).all()
    assert (pts[0, 0] - u.block.pose.p[0]).norm() > 0.2  # far from the block, not its centroid
    env.close()


def test_object_cells_restricts_every_choice_to_the_object_and_keeps_log_probs_finite():
    from tac_maniskill.reinforce.learned_provider import masked_logits

    env = gym.make("TAC-BlockTumble-v1", obs_mode="state", split="test", variation=0)
    env.reset(seed=0)
    provider = LearnedKeypoints(KeypointNet(), mode="sample", generator=torch.Generator().manual_seed(0), object_cells=True)
    for _ in range(5):
        provider(env.unwrapped)
        assert bool(provider.last.on_object.all()) and bool(provider.last.allowed[0, provider.last.cells[0, 0]])
    s = provider.last
    logits = masked_logits(provider.net(torch.rand(1, 3, 128, 128)), s.allowed)
    lp = log_prob(logits, s.cells)
    assert torch.isfinite(lp).all() and lp.item() > -torch.log(torch.tensor(1024.0)).item()  # fewer cells than 1024
    env.close()


def test_door_object_cells_are_the_handle_not_the_door_leaf():
    """On the door the keypoint belongs on the handle: only its pixels count as the object,
    so every sampled cell lifts to a point on the handle link."""
    from tac_maniskill.keypoints.capture import render_camera

    env = gym.make("TAC-DoorOpen-v1", obs_mode="state", split="test", variation=0, handle_family="config_a")
    env.reset(seed=0)
    u = env.unwrapped
    provider = LearnedKeypoints(KeypointNet(), mode="sample", generator=torch.Generator().manual_seed(0), object_cells=True)
    provider(u)
    handle_px = int(provider.last.mask.sum())
    whole = int(render_camera(u)["mask"].sum())  # all object links: frame, door leaf, handle
    assert 0 < handle_px < whole / 3
    handle = u.object_pose_matrix()[0, :3, 3]
    for _ in range(4):
        pts = provider(u)
        assert bool(provider.last.on_object.all())
        assert (pts[0, 0] - handle).norm() < 0.2  # on the lever (config_a levers are < 20 cm)
    env.close()


def test_sampled_policy_actions_are_seeded_per_episode(tmp_path, single_keypoint_policy):
    """--sampled-actions: the frozen policy samples, and an episode's seed fixes its samples."""
    from stable_baselines3 import PPO

    policy = PPO.load(single_keypoint_policy, device="cpu")

    def episode(sampled: bool) -> dict:
        # a fresh env each time: the first episode of an env instance and its later ones with
        # the same seed part once the finger touches the block (simulator state that a reset
        # does not restore; the observations at reset are equal)
        env = make_policy_env("TAC-BlockTumble-v1", "tac_keypoints_axes", split="test", variation=0, keypoints="ground_truth:top_center_2")
        try:
            return T.policy_episode(env, policy, seed=5, sampled=sampled)
        finally:
            env.close()

    a, b, greedy = episode(True), episode(True), episode(False)
    assert a == b and a["return"] != greedy["return"]
    assert T.run_path(T.Args(env_id="TAC-BlockTumble-v1", sampled_actions=True)).parent.name == "TAC-BlockTumble-v1-sampled_actions"
    res = evaluate_keypoints.main(evaluate_keypoints.Args(env_id="TAC-BlockTumble-v1", source="ground_truth", policy=single_keypoint_policy,
                                                          variations=1, sampled_actions=True))
    assert res["sampled_actions"] is True
