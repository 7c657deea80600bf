"""report.py on hand-made runs: the sample-efficiency column, the random-policy floor, and runs
grouped by the config they were trained with."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import report
from tac_maniskill.rl.checkpoints import find_checkpoint_metadata


def _evals(points):
    return [{"env_steps": s, "success_rate": g, "success_rate_sampled": p} for s, g, p in points]


#: what the earlier per-process update changed (train_ppo --rollout-envs 0 --obs-norm none --no-reward-norm)
PER_PROCESS = {"rollout_envs": 0, "obs_norm": "none", "reward_norm": False}
FROM_CLONE = {**PER_PROCESS, "init_from": "bc.zip", "demos": "bc.demos.npz", "ent_coef": 0.0, "learning_rate": 5e-5}


def _finished_runs(runs: Path, finals: dict, seed: int = 0, env_id: str = "TAC-BlockTumble-v1") -> None:
    """One finished run per exp name, ``{name: final}`` (a run of the method ``name`` with
    train_ppo's defaults) or ``{name: (final, config)}``; its held-out success 0 at the start and
    ``final`` at 50k."""
    for name, spec in finals.items():
        final, config = spec if isinstance(spec, tuple) else (spec, {"method": name})
        d = runs / env_id / name / f"seed{seed}"
        d.mkdir(parents=True)
        (d / "eval.json").write_text(json.dumps(_evals([(0, 0.0, 0.0), (50_000, final, final)])))
        (d / "state.json").write_text(json.dumps({"finished": True}))
        (d / "config.json").write_text(json.dumps({"env_id": env_id, "seed": seed, "exp_name": name, **config}))


def test_steps_to_threshold_is_where_the_mean_over_seeds_first_reaches_it():
    seeds = [_evals([(0, 0.0, 0.2), (10_000, 0.6, 0.8), (20_000, 1.0, 1.0)]),
             _evals([(0, 0.0, 0.0), (10_000, 0.8, 0.8), (20_000, 0.6, 1.0)])]
    assert report.steps_to(seeds, 0.8) == 20_000  # greedy means 0.0, 0.7, 0.8
    assert report.steps_to(seeds, 0.8, "success_rate_sampled") == 10_000  # sampled 0.1, 0.8, 1.0
    assert report.steps_to(seeds, 0.95) is None  # never: "not within budget"
    steps, mean, std = report.mean_curve(seeds)
    assert steps.tolist() == [0, 10_000, 20_000] and mean.tolist() == [0.0, 0.7, 0.8] and abs(std[1] - 0.1) < 1e-9


def test_random_rows_and_not_above_random_marks(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.2, "tac_keypoints_axes": 0.9})
    rnd = tmp_path / "random" / "TAC-BlockTumble-v1"
    rnd.mkdir(parents=True)
    for method, rate in (("tac_manual", 0.4), ("tac_keypoints_axes", 0.2667)):
        (rnd / f"{method}.json").write_text(json.dumps({"env_id": "TAC-BlockTumble-v1", "method": method, "success_rate": rate,
                                                        "results": [{}] * 15}))
    summary = report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None,
                                      random_dir=tmp_path / "random", keep_committed=False))
    block = summary["TAC-BlockTumble-v1"]
    assert block["random_tac_manual"] == {"mean": 0.4, "episodes": 15}
    assert block["tac_keypoints_axes"]["steps_to_0.8"] == 50_000 and block["tac_manual"]["steps_to_0.8"] is None
    text = (tmp_path / "out" / "table.md").read_text()
    assert "| TAC-BlockTumble-v1 | tac_manual | 0.200 (0.000) (not above random) |" in text
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | 0.900 (0.000) | 1 |" in text
    assert "| TAC-BlockTumble-v1 | random_tac_manual | 0.400 |" in text
    assert "| not within budget / not within budget |" in text and "| 50k / 50k |" in text
    assert (tmp_path / "out" / "curves_TAC-BlockTumble-v1.png").stat().st_size > 1000


def test_headline_table_puts_each_method_beside_its_floor_and_earlier_runs(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.6, "tac_manual_minibatch4": (0.4, {"method": "tac_manual", **PER_PROCESS}),
                          "tac_keypoints_axes_from_clone_demos": (0.95, {"method": "tac_keypoints_axes", **FROM_CLONE})})
    rnd = tmp_path / "random" / "TAC-BlockTumble-v1"
    rnd.mkdir(parents=True)
    (rnd / "tac_manual.json").write_text(json.dumps({"env_id": "TAC-BlockTumble-v1", "method": "tac_manual", "success_rate": 0.2,
                                                    "results": [{}] * 15}))
    report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None, random_dir=tmp_path / "random",
                            keep_committed=False))
    text = (tmp_path / "out" / "headline.md").read_text()
    assert "| TAC-BlockTumble-v1 | tac_manual | 0.600 / 0.600 (1) | not within budget | 0.200 | 0.400 / 0.400 (1) | – | 0.96 (0.03) |" in text
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | no finished run | – | – | – | 0.950 / 0.950 (1) | 0.932 (0.04) |" in text
    block = json.loads((tmp_path / "out" / "summary.json").read_text())["TAC-BlockTumble-v1"]
    assert report.from_scratch_groups(block, "tac_keypoints_axes") == (None, None)  # a clone's PPO is not from scratch
    assert report.from_scratch_groups(block, "tac_manual") == ("tac_manual", None)
    assert len(text.strip().splitlines()) == 2 + 12  # header, rule, 3 tasks x 4 methods


def test_headline_shows_a_door_row_of_the_earlier_latch_until_the_current_latch_has_one(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual_slipping_latch": (1.0, {"method": "tac_manual"})}, env_id="TAC-DoorOpen-v1")
    report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None, random_dir=None, keep_committed=False))
    text = (tmp_path / "out" / "headline.md").read_text()
    assert "| TAC-DoorOpen-v1 | tac_manual | no finished run (earlier latch: 1.000 / 1.000 (1)) | – |" in text
    _finished_runs(runs, {"tac_manual": 0.8}, env_id="TAC-DoorOpen-v1")
    report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None, random_dir=None, keep_committed=False))
    text = (tmp_path / "out" / "headline.md").read_text()
    assert "| TAC-DoorOpen-v1 | tac_manual | 0.800 / 0.800 (1) | 50k |" in text and "earlier latch" not in text
    assert "| TAC-DoorOpen-v1 | tac_manual_slipping_latch | 1.000 (0.000) | 1 |" in (tmp_path / "out" / "table.md").read_text()


def test_default_evaluation_interval():
    import train_ppo

    assert train_ppo.default_eval_every(500_000) == 50_000 and train_ppo.default_eval_every(1_000_000) == 100_000
    assert train_ppo.default_eval_every(100_000) == 25_000  # a button run: 4 evaluations, not 10


def _report(tmp_path, runs, **kw):
    return report.main(report.Args(**{**dict(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None, random_dir=None,
                                             keep_committed=False), **kw}))


def test_runs_are_grouped_by_their_config_not_by_their_name(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"manual_lr1e3": (0.3, {"method": "tac_manual", "learning_rate": 1e-3}),  # a free name
                          "tac_keypoints_axes": (0.7, {"method": "tac_keypoints_axes", "init_from": "bc.zip", "obs_norm": "none"})})
    # a run whose config predates exp_name: its folder names it; None means the task's preset
    d = runs / "TAC-BlockTumble-v1" / "tac_manual+obs_raw" / "seed0"
    d.mkdir(parents=True)
    (d / "eval.json").write_text(json.dumps(_evals([(50_000, 0.5, 0.6)])))
    (d / "state.json").write_text(json.dumps({"finished": True}))
    (d / "config.json").write_text(json.dumps({"env_id": "TAC-BlockTumble-v1", "method": "tac_manual", "obs_norm": "none", "tag": "obs_raw",
                                               "ent_coef": None, "priority_levels": None}))
    (d / "final.zip").write_bytes(b"a trained policy")
    block = _report(tmp_path, runs)["TAC-BlockTumble-v1"]
    assert block["manual_lr1e3"]["method"] == "tac_manual" and block["manual_lr1e3"]["settings"] == {"learning_rate": 1e-3}
    assert block["tac_manual+obs_raw"]["settings"] == {"obs_norm": "none"} and block["tac_manual+obs_raw"]["sampled"]["mean"] == 0.6
    assert block["tac_keypoints_axes"]["settings"] == {"obs_norm": "none", "init_from": True}
    text = (tmp_path / "out" / "table.md").read_text()
    scratch, clone = text.split("PPO started from a behaviour clone")
    assert "| TAC-BlockTumble-v1 | manual_lr1e3 | 0.300 (0.000) |" in scratch  # a tac_manual variant
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | 0.700 (0.000) |" in clone  # from a clone whatever its name
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | not run |" in scratch
    copy = json.loads((tmp_path / "out" / "runs" / "TAC-BlockTumble-v1" / "manual_lr1e3" / "seed0.json").read_text())
    assert copy["config"]["learning_rate"] == 1e-3 and copy["evals"][-1]["success_rate"] == 0.3  # the copy keeps the config
    # the trained policy comes along where the run has one
    kept = tmp_path / "out" / "runs" / "TAC-BlockTumble-v1" / "tac_manual+obs_raw" / "seed0.final.zip"
    assert kept.read_bytes() == b"a trained policy"
    meta = find_checkpoint_metadata(kept)  # what evaluate.py --checkpoint reads
    assert meta["env_id"] == "TAC-BlockTumble-v1" and meta["method"] == "tac_manual" and meta["obs_norm"] == "none"
    assert not (tmp_path / "out" / "runs" / "TAC-BlockTumble-v1" / "manual_lr1e3" / "seed0.final.zip").exists()
    # a second report reads the committed copies beside the kept policy's metadata, and reports the same
    again = _report(tmp_path, tmp_path / "no_runs", keep_committed=True)["TAC-BlockTumble-v1"]
    assert again["tac_manual+obs_raw"] == block["tac_manual+obs_raw"]


def test_a_group_is_one_configuration_and_one_run_per_name_and_seed(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"probe": (0.3, {"method": "tac_manual"})})
    _finished_runs(runs, {"probe": (0.4, {"method": "tac_manual", "minibatch_size": 60})}, seed=1)
    with pytest.raises(ValueError, match=r"'probe' holds runs of two configurations: minibatch_size=None in .*seed0, "
                                         r"minibatch_size=60 in .*seed1; give them their own --exp-name"):
        _report(tmp_path, runs)
    other = tmp_path / "runs2"
    _finished_runs(runs, {"tac_manual": 0.5})
    _finished_runs(other, {"tac_manual": 0.6})
    with pytest.raises(ValueError, match=r"runs/TAC-BlockTumble-v1/tac_manual/seed0 and .*runs2/TAC-BlockTumble-v1/tac_manual/seed0 are both "
                                         r"run seed0 of TAC-BlockTumble-v1 'tac_manual'"):
        _report(tmp_path, runs, run_dir=[runs, other])


def test_the_door_handle_reward_radius_is_a_setting_of_its_group(tmp_path):
    runs = tmp_path / "runs"
    door = "TAC-DoorOpen-v1"
    _finished_runs(runs, {"tac_keypoints_axes": 0.0, "tac_keypoints_axes_handle_r0.08": (0.9, {"method": "tac_keypoints_axes",
                                                                                               "handle_reward_radius": 0.08})}, env_id=door)
    summary = _report(tmp_path, runs)[door]
    assert summary["tac_keypoints_axes_handle_r0.08"]["settings"] == {"handle_reward_radius": 0.08}
    assert summary["tac_keypoints_axes"]["mean"] == 0.0  # the paper's reward keeps the method's row
    assert "| TAC-DoorOpen-v1 | tac_keypoints_axes_handle_r0.08 | 0.900 (0.000) |" in (tmp_path / "out" / "table.md").read_text()
    # the hand-gated runs lead the door's cell, the paper's reward beside them, steps to 0.8 alike
    assert "| TAC-DoorOpen-v1 | tac_keypoints_axes | hand on the lever (0.08 m): 0.900 / 0.900 (1); paper's reward: 0.000 / 0.000 (1) " \
           "| 50k (paper's reward: not within budget) |" in (tmp_path / "out" / "headline.md").read_text()
    assert report.from_scratch_groups(summary, "tac_keypoints_axes") == ("tac_keypoints_axes", "tac_keypoints_axes_handle_r0.08")
    assert report.from_scratch_groups(summary, "tac_manual") == (None, None)
    assert (tmp_path / "out" / "curves_from_scratch_TAC-DoorOpen-v1.png").stat().st_size > 1000
    _finished_runs(runs, {"tac_keypoints_axes_handle_r0.08": (0.8, {"method": "tac_keypoints_axes", "handle_reward_radius": 0.05})},
                   seed=1, env_id=door)
    with pytest.raises(ValueError, match=r"holds runs of two configurations: handle_reward_radius=0.08 in .*seed0, "
                                         r"handle_reward_radius=0.05 in .*seed1"):
        _report(tmp_path, runs)


def test_committed_copies_need_their_config(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.5})
    _report(tmp_path, runs)
    summary = _report(tmp_path, tmp_path / "gone", keep_committed=True)  # the run folder is gone, its copy reports it
    assert summary["TAC-BlockTumble-v1"]["tac_manual"]["mean"] == 0.5
    old = tmp_path / "out" / "runs" / "TAC-BlockTumble-v1" / "tac_manual+minibatch4" / "seed0.json"
    old.parent.mkdir(parents=True)
    old.write_text(json.dumps(_evals([(50_000, 0.4, 0.4)])))  # a bare history under a label, from before the conversion
    with pytest.raises(ValueError, match=r"tac_manual\+minibatch4/seed0\.json is an evaluation history without its run's config .*"
                                         r"python scripts/convert_results_to_exp_names\.py"):
        _report(tmp_path, tmp_path / "gone", keep_committed=True)


def test_unfinished_runs_are_listed_in_progress_and_kept_out_of_the_results(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.9})
    running = runs / "TAC-BlockTumble-v1" / "tac_keypoints_axes" / "seed1"
    running.mkdir(parents=True)
    (running / "eval.json").write_text(json.dumps(_evals([(50_000, 0.4, 0.6), (100_000, 0.7333, 0.8)])))
    (running / "state.json").write_text(json.dumps({"finished": False, "timesteps": 130_000,
                                                    "config": {"method": "tac_keypoints_axes", "total_steps": 500_000}}))
    aside = runs / "_discarded" / "tac_manual" / "seed0"
    aside.mkdir(parents=True)
    (aside / "state.json").write_text(json.dumps({"finished": False, "timesteps": 5}))
    fresh = runs / "TAC-DoorOpen-v1" / "tac_manual" / "seed0"
    fresh.mkdir(parents=True)
    (fresh / "state.json").write_text(json.dumps({"finished": False, "timesteps": 10_000, "config": {"total_steps": 1_000_000}}))
    from torch.utils.tensorboard import SummaryWriter

    for log, points in (("ppo_0", [(4_800, 0.0, 0.2, 0.4), (9_600, 0.05, 0.1, 1.3)]), ("ppo_1", [(14_400, 0.1, 0.05, 1.4)])):
        with SummaryWriter(str(fresh / "tb" / log)) as w:  # a resumed run writes a second log
            for step, success, dist, angle in points:
                w.add_scalar("rollout/success", success, step)
                w.add_scalar("rollout/best_tcp_to_handle", dist, step)
                w.add_scalar("rollout/best_handle_angle", angle, step)
                w.add_scalar("rollout/ep_rew_mean", -46.0, step)
    summary = report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None, random_dir=None,
                                      keep_committed=False))
    assert "tac_keypoints_axes" not in summary["TAC-BlockTumble-v1"] and "TAC-DoorOpen-v1" not in summary
    text = (tmp_path / "out" / "in_progress.md").read_text()
    assert "| TAC-DoorOpen-v1 | tac_manual | seed0 | 10k / 1000k | none yet | 14k: 0.10; handle_angle 1.400; tcp_to_handle 0.050 |" in text
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | seed1 | 130k / 500k | 100k: 0.733 / 0.800 | – |" in text
    assert "| TAC-BlockTumble-v1 | tac_manual |" not in text  # finished: in the results, not here
    assert "_discarded" not in text


def test_training_returns_come_from_the_runs_tensorboard_log_where_the_record_lacks_them(tmp_path):
    """Runs trained before train_ppo recorded ``train_return`` get it from their log's
    ``rollout/ep_rew_mean`` (the last update at or before each evaluation); the table and the
    summary show it at half the budget and at the end, so a run that stays low can be told
    still rising from flat."""
    from torch.utils.tensorboard import SummaryWriter

    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.0})
    d = runs / "TAC-BlockTumble-v1" / "tac_manual" / "seed0"
    for log, points in (("ppo_0", [(2_400, -50.0), (24_000, -40.0)]), ("ppo_1", [(26_400, -30.0), (48_000, -20.0), (52_800, 5.0)])):
        with SummaryWriter(str(d / "tb" / log)) as w:  # a resumed run writes a second log
            for step, value in points:
                w.add_scalar("rollout/ep_rew_mean", value, step)
    summary = _report(tmp_path, runs)
    row = summary["TAC-BlockTumble-v1"]["tac_manual"]
    # evaluations at 0 (no update logged yet: none) and 50k (the last update at or before it, 48k: -20, not 52.8k's 5);
    # with one point the curve is flat, so half the budget reads -20 too
    assert row["train_return"] == {"half": -20.0, "end": -20.0, "seeds": 1}
    record = json.loads((tmp_path / "out" / "runs" / "TAC-BlockTumble-v1" / "tac_manual" / "seed0.json").read_text())
    assert "train_return" not in record["evals"][0] and record["evals"][1]["train_return"] == -20.0
    assert "| -20.0 → -20.0 |" in (tmp_path / "out" / "table.md").read_text()
    # a run that records it itself keeps its own numbers; a seed without them is counted apart
    _finished_runs(runs, {"tac_manual": 0.0}, seed=1)
    (runs / "TAC-BlockTumble-v1" / "tac_manual" / "seed1" / "eval.json").write_text(json.dumps(
        [{"env_steps": 0, "success_rate": 0.0}, {"env_steps": 25_000, "success_rate": 0.0, "train_return": -40.0},
         {"env_steps": 50_000, "success_rate": 0.0, "train_return": 10.0}]))
    _finished_runs(runs, {"tac_manual": 0.0}, seed=2)
    row = _report(tmp_path, runs)["TAC-BlockTumble-v1"]["tac_manual"]
    assert row["train_return"] == {"half": -30.0, "end": -5.0, "seeds": 2}  # (-20 + -40) / 2, (-20 + 10) / 2
    assert "| -30.0 → -5.0 (2 of 3 seeds) |" in (tmp_path / "out" / "table.md").read_text()
    assert (tmp_path / "out" / "curves_TAC-BlockTumble-v1.png").stat().st_size > 1000
