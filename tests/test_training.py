"""PPO training script: bad input, run-directory protection, kill-and-resume, evaluation."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]

import evaluate
import report
import train_ppo
from tac_maniskill.rl.presets import rollout_n_steps


def small_args(tmp_path: Path, **kw) -> train_ppo.Args:
    base = dict(env_id="TAC-ButtonPress-v1", method="ee_space", total_steps=480, num_envs=1, run_dir=tmp_path,
                checkpoint_every=120, eval_every=480, eval_variations=1, rollout_envs=1)  # 120-sample updates: quick
    base.update(kw)
    return train_ppo.Args.for_task(**base)


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="unknown method 'sac'"):
        train_ppo.main(small_args(tmp_path, method="sac"))
    with pytest.raises(ValueError, match="unknown env id"):
        train_ppo.main(small_args(tmp_path, env_id="TAC-Juggle-v1"))
    with pytest.raises(ValueError, match="total_steps=0 must be positive"):
        train_ppo.main(small_args(tmp_path, total_steps=0))
    with pytest.raises(ValueError, match="rollout_envs=-1"):
        train_ppo.main(small_args(tmp_path, rollout_envs=-1))
    with pytest.raises(ValueError, match=r"minibatch_size=7: allowed a divisor > 1 of the update's 120 samples"):
        train_ppo.main(small_args(tmp_path, minibatch_size=7))
    with pytest.raises(ValueError, match="minibatch_size=1"):
        train_ppo.main(small_args(tmp_path, minibatch_size=1))
    with pytest.raises(ValueError, match="minibatch_size=960"):
        train_ppo.main(small_args(tmp_path, minibatch_size=960, rollout_envs=4))
    with pytest.raises(ValueError, match="learning_rate=0.0 must be positive"):
        train_ppo.main(small_args(tmp_path, learning_rate=0.0))
    with pytest.raises(ValueError, match="ent_coef=-0.1"):
        train_ppo.main(small_args(tmp_path, ent_coef=-0.1))
    with pytest.raises(ValueError, match="--exp-name 'a/b': allowed 1-80 letters"):
        train_ppo.main(small_args(tmp_path, exp_name="a/b"))
    with pytest.raises(ValueError, match=r"--exp-name 'ee_space\+a/b': allowed"):  # the deprecated --tag names <method>+<tag>
        train_ppo.main(small_args(tmp_path, tag="a/b"))
    with pytest.raises(ValueError, match="--exp-name 'tac_manual' is the default name of method tac_manual's runs"):
        train_ppo.main(small_args(tmp_path, exp_name="tac_manual"))
    with pytest.raises(ValueError, match="give one"):
        train_ppo.main(small_args(tmp_path, exp_name="a", tag="b"))
    with pytest.raises(ValueError, match="--handle-reward-radius 0.08: allowed for TAC-DoorOpen-v1 only"):
        train_ppo.main(small_args(tmp_path, handle_reward_radius=0.08))
    with pytest.raises(ValueError, match="--handle-reward-radius 0.0: allowed for TAC-DoorOpen-v1 only, a distance"):
        train_ppo.main(small_args(tmp_path, env_id="TAC-DoorOpen-v1", handle_reward_radius=0.0))
    assert not any(tmp_path.rglob("state.json"))  # nothing written for a bad name
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="needs a CUDA GPU"):
            train_ppo.main(small_args(tmp_path, sim_backend="physx_cuda"))


def test_batched_sim_path_trains(tmp_path, monkeypatch):
    """--sim-backend physx_cuda end to end, its batched env run on the CPU simulator (one env)
    because this machine has no GPU: PPO trains on it, checkpoints and evaluates."""
    import tac_maniskill.rl.envs as rl_envs

    real = rl_envs.make_batched_vec_env
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(rl_envs, "make_batched_vec_env", lambda **kw: real(**{**kw, "sim_backend": "physx_cpu"}))
    out = train_ppo.main(small_args(tmp_path, sim_backend="physx_cuda", num_envs=1))
    state = json.loads((out / "state.json").read_text())
    assert state["finished"] and state["timesteps"] == 480 and state["config"]["sim_backend"] == "physx_cuda"
    assert (out / "final.zip").exists() and 0.0 <= state["evals"][-1]["success_rate"] <= 1.0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb = EventAccumulator(str(next((out / "tb").iterdir())), size_guidance={"scalars": 0})
    tb.Reload()
    assert {"rollout/best_tcp_to_button", "rollout/best_press_fraction"} <= set(tb.Tags()["scalars"])  # the batched infos carry them


def test_default_update_is_the_papers_on_any_number_of_processes(tmp_path):
    """Table III per update, as with the paper's ~20 envs: 2400 samples in minibatches of 80
    (door 4800 / 120), on 1 or N processes; the model train_ppo builds for one process has them
    and config.json records them."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tac_maniskill.rl.envs import env_factory

    for num_envs in (1, 2, 3):
        assert train_ppo.update_sizes(train_ppo.Args.for_task("TAC-BlockTumble-v1", num_envs=num_envs)) == {
            "n_steps_per_env": 2400 // num_envs, "samples": 2400, "minibatch": 80}
        assert train_ppo.update_sizes(train_ppo.Args.for_task("TAC-DoorOpen-v1", num_envs=num_envs))["minibatch"] == 120
    assert train_ppo.update_sizes(train_ppo.Args.for_task("TAC-DoorOpen-v1", num_envs=4))["samples"] == 4800
    for env_id, samples, minibatch in (("TAC-BlockTumble-v1", 2400, 80), ("TAC-DoorOpen-v1", 4800, 120)):
        venv = DummyVecEnv([env_factory(env_id=env_id, method="tac_manual", split="train")])
        model = train_ppo.make_model(train_ppo.Args.for_task(env_id, method="tac_manual", num_envs=1), venv)
        assert (model.n_steps * model.n_envs, model.batch_size, model.n_epochs) == (samples, minibatch, 4)
        venv.close()
    out = train_ppo.main(small_args(tmp_path, rollout_envs=2, total_steps=240, eval_every=240))
    update = json.loads((out / "config.json").read_text())["update"]
    assert update == {"n_steps_per_env": 240, "samples": 240, "minibatch": 8, "epochs": 4, "gradient_steps": 120}


def test_rollout_matches_the_papers_parallel_envs(tmp_path):
    assert rollout_n_steps(120, 20, 2) == 1200 and rollout_n_steps(240, 20, 4) == 1200
    assert rollout_n_steps(120, 0, 2) == 120
    # a real run: 4 "paper envs" of 120 steps on one process -> one update of 480 samples
    out = train_ppo.main(small_args(tmp_path, rollout_envs=4))
    from stable_baselines3 import PPO

    model = PPO.load(out / "final.zip", device="cpu")
    assert model.n_steps == 480 and model.batch_size == 480 // 30


def test_minibatch_size_overrides_the_papers_split(tmp_path):
    from stable_baselines3 import PPO

    out = train_ppo.main(small_args(tmp_path, minibatch_size=60, total_steps=240, eval_every=240, exp_name="ee_space_mb60"))
    assert out.parent.name == "ee_space_mb60"  # filed apart from the paper-split runs by its name
    assert json.loads((out / "final.json").read_text())["minibatch_size"] == 60  # shipped beside the policy by ship.py
    config = json.loads((out / "config.json").read_text())
    assert (config["exp_name"], config["minibatch_size"], config["method"]) == ("ee_space_mb60", 60, "ee_space")
    model = PPO.load(out / "final.zip", device="cpu")
    assert model.n_steps == 120 and model.batch_size == 60  # the paper's split of 120 samples would be 4


def test_finished_run_is_not_overwritten_and_evaluates(tmp_path, monkeypatch):
    out = train_ppo.main(small_args(tmp_path))
    state = json.loads((out / "state.json").read_text())
    assert state["finished"] and state["timesteps"] == 480
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb = EventAccumulator(str(next((out / "tb").iterdir())), size_guidance={"scalars": 0})
    tb.Reload()
    closest = [e.value for e in tb.Scalars("rollout/best_tcp_to_button")]  # 4 episodes of 120 steps: the button's measures
    pressed = [e.value for e in tb.Scalars("rollout/best_press_fraction")]
    assert closest and all(0.0 <= d < 1.0 for d in closest) and pressed and all(p >= 0.0 for p in pressed)
    last = json.loads((out / "eval.json").read_text())[-1]
    assert last["env_steps"] == 480 and 0.0 <= last["success_rate_sampled"] <= 1.0  # --eval-sampled is on by default
    # the training curve beside it: the training episodes that ended up to the evaluation (4 of at most 120 steps, or more)
    assert last["train_episodes"] >= 4 and 0.0 <= last["train_success"] <= 1.0 and np.isfinite(last["train_return"])
    assert set(last["train_best"]) == {"best_tcp_to_button", "best_press_fraction"} and 0.0 <= last["train_best"]["best_tcp_to_button"] < 1.0
    with pytest.raises(FileExistsError, match="finished run"):
        train_ppo.main(small_args(tmp_path))
    # --resume on a finished run is a no-op; --force starts over
    assert train_ppo.main(small_args(tmp_path, resume=True)) == out
    # evaluation: right task works, another task or method is refused
    res = evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=out / "final.zip", episodes_per_variation=1, variations=2))
    assert res["method"] == "ee_space" and len(res["results"]) == 2 and 0.0 <= res["success_rate"] <= 1.0
    assert res["deterministic"] is True
    sampled = [evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=out / "final.zip", episodes_per_variation=1,
                                           variations=1, deterministic=False, seed=3)) for _ in range(2)]
    assert sampled[0]["deterministic"] is False and sampled[0]["results"] == sampled[1]["results"]
    greedy = evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=out / "final.zip", episodes_per_variation=1,
                                         variations=1, seed=3))
    assert sampled[0]["results"][0]["return"] != greedy["results"][0]["return"]  # same episode seed, sampled actions
    with pytest.raises(ValueError, match="trained on TAC-ButtonPress-v1"):
        evaluate.main(evaluate.Args(env_id="TAC-DoorOpen-v1", checkpoint=out / "final.zip"))
    with pytest.raises(ValueError, match="trained with method 'ee_space'"):
        evaluate.main(evaluate.Args(env_id="TAC-ButtonPress-v1", checkpoint=out / "final.zip", method="tac_manual"))
    # shipping copies the finished policy with its metadata; an unfinished run is refused
    import ship

    monkeypatch.setattr(ship, "assets_dir", lambda: tmp_path / "assets")
    dest = ship.main(ship.Policy(run=out, name="test"))
    assert dest.name == "TAC-ButtonPress-v1_ee_space_test.zip" and dest.stat().st_size > 1000
    assert json.loads(dest.with_suffix(".json").read_text())["env_id"] == "TAC-ButtonPress-v1"
    with pytest.raises(ValueError, match="not a finished run"):
        ship.main(ship.Policy(run=tmp_path / "nothing"))
    summary = report.main(report.Args(run_dir=tmp_path, out=tmp_path / "results"))
    assert summary["TAC-ButtonPress-v1"]["ee_space"]["seeds"] == 1
    assert summary["TAC-ButtonPress-v1"]["ee_space"]["sampled"] == {
        "mean": last["success_rate_sampled"], "std": 0.0, "seeds": 1, "steps_to_0.8": 480 if last["success_rate_sampled"] >= 0.8 else None}
    assert "| TAC-ButtonPress-v1 | ee_space |" in (tmp_path / "results" / "table.md").read_text()
    # a run evaluated before --eval-sampled takes its sampled success from evaluate.py's JSON
    (out / "eval.json").write_text(json.dumps([{k: v for k, v in e.items() if k != "success_rate_sampled"}
                                               for e in json.loads((out / "eval.json").read_text())]))
    extra = tmp_path / "sampled" / "TAC-ButtonPress-v1" / "ee_space" / "seed0.json"
    extra.parent.mkdir(parents=True)
    extra.write_text(json.dumps({**sampled[0], "success_rate": 0.25}))
    summary = report.main(report.Args(run_dir=tmp_path, out=tmp_path / "results", sampled_dir=tmp_path / "sampled"))
    assert summary["TAC-ButtonPress-v1"]["ee_space"]["sampled"]["mean"] == 0.25
    assert (tmp_path / "results" / "curves_TAC-ButtonPress-v1.png").stat().st_size > 1000
    # behaviour clones (pretrain_bc.py JSONs) get a table of their own, mean (std) over seeds
    clones = tmp_path / "clones"
    clones.mkdir()
    for seed, (greedy, sampled) in enumerate([(1.0, 0.8), (0.6, 1.0)]):
        (clones / f"s{seed}.json").write_text(json.dumps({
            "env_id": "TAC-BlockTumble-v1", "method": "tac_keypoints_axes", "seed": seed, "keypoints": "ground_truth",
            "eval_keypoints": "descriptor", "demos_kept": 40 - seed, "demo_steps": 1200, "success_rate": greedy, "success_rate_sampled": sampled}))
    (clones / "l1.json").write_text(json.dumps({  # another number of priority levels than the task's: a row of its own
        "env_id": "TAC-BlockTumble-v1", "method": "tac_keypoints_axes", "seed": 0, "keypoints": "ground_truth", "priority_levels": 1,
        "eval_keypoints": "descriptor", "demos_kept": 30, "demo_steps": 900, "success_rate": 0.0}))
    (clones / "door_2l.json").write_text(json.dumps({  # a clone of the two-level door plan: a row of its own
        "env_id": "TAC-DoorOpen-v1", "method": "tac_keypoints_axes", "seed": 0, "keypoints": "ground_truth", "args": {"two_level_plan": True},
        "eval_keypoints": "descriptor", "demos_kept": 40, "demo_steps": 4000, "success_rate": 1.0}))
    report.main(report.Args(run_dir=tmp_path, out=tmp_path / "results", sampled_dir=tmp_path / "sampled", clone_dir=clones))
    block_clones = json.loads((tmp_path / "results" / "clones.json").read_text())["TAC-BlockTumble-v1"]
    assert block_clones["tac_keypoints_axes, 1 priority level, descriptor keypoints"]["seeds"] == 1
    door_clones = json.loads((tmp_path / "results" / "clones.json").read_text())["TAC-DoorOpen-v1"]
    assert list(door_clones) == ["tac_keypoints_axes, descriptor keypoints, two-level plan"]
    c = block_clones["tac_keypoints_axes, descriptor keypoints"]
    assert (c["mean"], c["std"], c["seeds"], c["sampled"]["mean"], c["demos_kept"]) == (0.8, 0.2, 2, 0.9, [40, 39])
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes, descriptor keypoints | 0.800 (0.200) | 2 | 0.900 (0.100) | 40, 39 |" in (
        tmp_path / "results" / "table.md").read_text()
    # the copies under results/runs keep a run in the table once its folder is gone
    import shutil

    shutil.rmtree(tmp_path / "TAC-ButtonPress-v1")
    summary = report.main(report.Args(run_dir=[tmp_path / "nothing_here"], out=tmp_path / "results", sampled_dir=None))
    assert summary["TAC-ButtonPress-v1"]["ee_space"]["sampled"]["mean"] == 0.25
    with pytest.raises(FileNotFoundError, match="no finished runs"):
        report.main(report.Args(run_dir=[tmp_path / "nothing_here"], out=tmp_path / "results", keep_committed=False))


def test_kill_and_resume_loses_at_most_one_checkpoint_interval(tmp_path):
    cmd = [sys.executable, str(ROOT / "baselines" / "train_ppo.py"), "--env-id", "TAC-ButtonPress-v1", "--method", "ee_space",
           "--total-steps", "1440", "--num-envs", "1", "--run-dir", str(tmp_path), "--checkpoint-every", "240",
           "--eval-every", "100000", "--eval-variations", "1", "--rollout-envs", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    out = tmp_path / "TAC-ButtonPress-v1" / "ee_space" / "seed0"
    deadline = time.time() + 240
    try:
        while time.time() < deadline:
            state_file = out / "state.json"
            if state_file.exists() and json.loads(state_file.read_text()).get("timesteps", 0) >= 480:
                break
            time.sleep(0.5)
        else:
            pytest.fail("training made no checkpoint at 480 steps in time")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    killed_at = json.loads((out / "state.json").read_text())["timesteps"]
    assert not json.loads((out / "state.json").read_text())["finished"]
    with pytest.raises(FileExistsError, match="unfinished run"):
        train_ppo.main(small_args(tmp_path, total_steps=1440, checkpoint_every=240, eval_every=100000))
    from stable_baselines3 import PPO

    resumed_from = PPO.load(out / "checkpoints" / "latest.zip").num_timesteps
    assert resumed_from >= killed_at >= 480
    train_ppo.main(small_args(tmp_path, total_steps=1440, checkpoint_every=240, eval_every=100000, resume=True))
    state = json.loads((out / "state.json").read_text())
    assert state["finished"] and state["timesteps"] == 1440


def test_run_folders_are_named_by_exp_name_not_by_their_settings():
    """runs/<env id>/<exp name>/seed<k>: the method by default whatever the settings, --exp-name
    otherwise; the deprecated --tag names <method>+<tag> (the folders it made before)."""
    from tac_maniskill.rl.runs import check_exp_name

    def folder(**kw):
        return train_ppo.run_path(train_ppo.Args.for_task(**kw)).relative_to("runs").parts

    assert folder(method="tac_keypoints_axes") == ("TAC-ButtonPress-v1", "tac_keypoints_axes", "seed0")
    assert folder(method="tac_keypoints", keypoints="ground_truth")[1] == "tac_keypoints"  # settings do not rename it
    assert folder(method="tac_manual", init_from=Path("bc.zip"), minibatch_size=60, priority_levels=3)[1] == "tac_manual"
    assert folder(env_id="TAC-DoorOpen-v1", method="tac_manual", seed=4, exp_name="manual_lr5e5") == ("TAC-DoorOpen-v1", "manual_lr5e5", "seed4")
    assert folder(method="tac_manual", tag="obs_raw")[1] == "tac_manual+obs_raw"
    for good in ("two-level", "tac_keypoints_axes_from_clone", "tac_manual+obs_raw", "a.b", "x" * 80):
        assert check_exp_name(good) == good
    for bad in ("", "a b", "x" * 81, "a/b", "../up", "-x", ".hidden", "random_tac_manual"):
        with pytest.raises(ValueError, match="--exp-name"):
            check_exp_name(bad)


def test_a_config_json_gives_back_the_runs_arguments():
    """What labels used to encode (provider, priority levels, minibatch, init, demos, tag) is in
    config.json; Args.from_config reads it back, old configs' None meaning the task's preset."""
    args = train_ppo.Args.for_task("TAC-BlockTumble-v1", method="tac_keypoints_axes", keypoints="ground_truth:top_center_2", priority_levels=1,
                                   minibatch_size=60, init_from=Path("bc.zip"), demos=Path("bc.demos.npz"), exp_name="single", seed=2)
    config = {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(args).items()} | {"update": {"samples": 2400}}
    assert train_ppo.Args.from_config(config) == args
    # a config written before the presets were resolved (None), before exp_name and obs_norm existed, with retired keys
    old = {"env_id": "TAC-DoorOpen-v1", "method": "tac_manual", "seed": 1, "total_steps": None, "priority_levels": None, "ent_coef": None,
           "learning_rate": None, "normalize": False, "tag": None}
    back = train_ppo.Args.from_config(old)
    assert back == train_ppo.Args.for_task("TAC-DoorOpen-v1", method="tac_manual", seed=1)
    assert (back.total_steps, back.priority_levels, back.ent_coef, back.learning_rate) == (1_000_000, 2, 0.01, 2.5e-4)
    assert back.exp_name is None and train_ppo.exp_name(back) == "tac_manual"
    # a Python caller gets the presets of the task it names, as the command line does
    assert train_ppo.Args(env_id="TAC-DoorOpen-v1", method="tac_manual") == train_ppo.cli(["--env-id", "TAC-DoorOpen-v1", "--method", "tac_manual"])


def test_resume_accepts_the_config_it_wrote_before_and_refuses_a_changed_setting(tmp_path):
    class Venv:
        closed = False

        def close(self):
            self.closed = True

    saved = {"env_id": "TAC-BlockTumble-v1", "method": "tac_manual", "seed": 0, "total_steps": 500000, "keypoints": "descriptor",
             "priority_levels": None, "ent_coef": None, "learning_rate": None, "rollout_envs": 20, "minibatch_size": None,
             "reward_norm": True, "obs_norm": "running", "tag": None, "handle_reward_radius": None,
             "update": {"samples": 2400, "minibatch": 80}}
    (tmp_path / "config.json").write_text(json.dumps(saved))
    grid = train_ppo.cli(["--env-id", "TAC-BlockTumble-v1", "--method", "tac_manual", "--seed", "0", "--num-envs", "1",
                          "--checkpoint-every", "10000", "--resume"])
    train_ppo._check_resume_config(grid, tmp_path, Venv())  # the from-scratch grid's command resumes its runs
    for key, value in (("obs_norm", "none"), ("ent_coef", 0.0), ("priority_levels", 1), ("method", "tac_keypoints"),
                       ("handle_reward_radius", 0.08)):
        venv = Venv()
        with pytest.raises(ValueError, match=rf"--resume of .*: it was run with {key}=.*give the new setting its own --exp-name"):
            train_ppo._check_resume_config(dataclasses.replace(grid, **{key: value}), tmp_path, venv)
        assert venv.closed


def test_command_line_defaults_are_the_named_tasks_presets(capsys):
    door = train_ppo.cli(["--env-id", "TAC-DoorOpen-v1", "--method", "tac_manual"])
    assert (door.total_steps, door.priority_levels, door.ent_coef, door.learning_rate) == (1_000_000, 2, 0.01, 2.5e-4)
    button = train_ppo.cli(["--method=ee_space", "--total-steps", "30000"])
    assert (button.env_id, button.total_steps, button.priority_levels) == ("TAC-ButtonPress-v1", 30000, 1)
    assert train_ppo.cli(["--env_id=TAC-BlockTumble-v1"]).total_steps == 500_000
    for argv, bad in ((["--env-id", "TAC-Juggle-v1"], "TAC-Juggle-v1"), (["--method", "sac"], "sac"), (["--obs-norm", "batch"], "batch")):
        with pytest.raises(SystemExit) as e:
            train_ppo.cli(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert f"invalid choice '{bad}'" in err and "Expected one of" in err
    with pytest.raises(SystemExit):
        train_ppo.cli(["--env-id", "TAC-DoorOpen-v1", "--help"])
    out = capsys.readouterr().out
    assert "(default: 1000000)" in out and "--exp-name" in out


def test_action_log_records_what_the_simulator_was_asked_and_replays(tmp_path):
    """train_ppo --record-actions: the pd_ee_delta_pose actions the TAC wrapper sent, episode
    by episode; replay_action_log (bench_training, bench_reinforce) steps the bare task through exactly those."""
    import numpy as np

    from tac_maniskill.rl.envs import make_policy_env, replay_action_log

    path = tmp_path / "actions.npz"
    env = make_policy_env("TAC-ButtonPress-v1", "tac_manual", split="train", action_log=str(path))
    env.reset(seed=3)
    for _ in range(4):
        env.step(env.action_space.sample())
    env.reset()
    for _ in range(2):
        env.step(env.action_space.sample())
    env.close()
    log = np.load(path)
    assert log["actions"].shape == (12, 7) and log["episode_starts"].tolist() == [0, 8] and log["reset_seeds"].tolist() == [3, -1]
    assert np.abs(log["actions"]).max() <= 1.0
    seconds, cpu_seconds, policy_steps = replay_action_log("TAC-ButtonPress-v1", "tac_manual", path)
    assert policy_steps == 6 and seconds > 0 and cpu_seconds > 0
    with pytest.raises(ValueError, match="--record-actions needs one CPU env process"):
        train_ppo.main(small_args(tmp_path, record_actions=path, num_envs=2))


def test_handle_families_train_one_process_per_family_and_evaluate_each(tmp_path, monkeypatch):
    made, evaluated = [], []
    real_factory, real_eval = train_ppo.env_factory, train_ppo.evaluate_policy

    def factory(**kw):
        made.append(kw["handle_family"])
        return real_factory(**kw)

    def spy_eval(model, env_id, method, variations, handle_family=None, keypoints=None, **kw):
        evaluated.append((handle_family, keypoints))
        return real_eval(model, env_id, method, variations, handle_family=handle_family, keypoints=keypoints, **kw)

    monkeypatch.setattr(train_ppo, "env_factory", factory)
    monkeypatch.setattr(train_ppo, "evaluate_policy", spy_eval)
    args = small_args(tmp_path, env_id="TAC-DoorOpen-v1", method="tac_keypoints_axes", keypoints="jittered:handle_top",
                      eval_keypoints="ground_truth:handle_top", priority_levels=2, handle_families=("simple", "config_a"),
                      num_envs=2, total_steps=240, eval_every=240, eval_sampled=False)
    out = train_ppo.main(args)
    assert made == ["simple", "config_a"]
    assert evaluated == [("simple", "ground_truth:handle_top"), ("config_a", "ground_truth:handle_top")]
    entry = json.loads((out / "eval.json").read_text())[-1]
    per = entry["per_family"]
    assert set(per) == {"simple", "config_a"}
    assert entry["success_rate"] == pytest.approx((per["simple"]["success_rate"] + per["config_a"]["success_rate"]) / 2)
    assert json.loads((out / "config.json").read_text())["handle_families"] == ["simple", "config_a"]


def test_train_variations_reach_every_training_env_and_are_recorded(tmp_path, monkeypatch):
    pools = []
    real_factory = train_ppo.env_factory

    def factory(**kw):
        pools.append(kw.get("variation_pool"))
        return real_factory(**kw)

    monkeypatch.setattr(train_ppo, "env_factory", factory)
    out = train_ppo.main(small_args(tmp_path, train_variations=(4, 9), num_envs=2, total_steps=240, eval_every=240, eval_sampled=False))
    assert pools == [(4, 9), (4, 9)]
    assert json.loads((out / "config.json").read_text())["train_variations"] == [4, 9]

    class Venv:
        def close(self):
            pass

    train_ppo._check_resume_config(small_args(tmp_path, train_variations=(4, 9)), out, Venv())
    with pytest.raises(ValueError, match=r"it was run with train_variations=\[4, 9\], not \(4,\)"):
        train_ppo._check_resume_config(small_args(tmp_path, train_variations=(4,)), out, Venv())


def test_train_variations_bad_index_names_the_allowed_range(tmp_path):
    with pytest.raises(ValueError, match=r"--train-variations 100: allowed indices of TAC-ButtonPress-v1's default train split, ints in \[0, 99\]"):
        train_ppo.main(small_args(tmp_path, train_variations=(1, 100)))
    assert not any(tmp_path.rglob("state.json"))


def test_handle_families_bad_inputs(tmp_path):
    door = dict(env_id="TAC-DoorOpen-v1", method="tac_keypoints_axes", keypoints="ground_truth")
    with pytest.raises(ValueError, match="--handle-families is only for TAC-DoorOpen-v1"):
        train_ppo.main(small_args(tmp_path, handle_families=("simple",)))
    with pytest.raises(ValueError, match=r"--handle-families 'round': not a handle family; allowed \['simple'"):
        train_ppo.main(small_args(tmp_path, **door, handle_families=("round",)))
    with pytest.raises(ValueError, match="a family is named twice"):
        train_ppo.main(small_args(tmp_path, **door, handle_families=("simple", "simple"), num_envs=2))
    with pytest.raises(ValueError, match="--num-envs a multiple of 2 .* not 3"):
        train_ppo.main(small_args(tmp_path, **door, handle_families=("simple", "config_a"), num_envs=3))
    with pytest.raises(ValueError, match="eval_keypoints='nowhere'"):
        train_ppo.main(small_args(tmp_path, **door, eval_keypoints="nowhere"))
    assert not any(tmp_path.rglob("state.json"))
