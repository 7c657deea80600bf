"""A run directory whose state.json is corrupt: a clear error naming the file and what to do
(--force, or delete it and --resume from the intact checkpoint), before any env is built."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

from tac_maniskill.rl.runs import CorruptRunFile, prepare_run_dir, read_run_state, rebuild_run_state

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_under_test", ROOT / "baselines" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve the Args annotations through it
    spec.loader.exec_module(module)
    return module


def test_prepare_run_dir_names_a_corrupt_state_file(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "state.json").write_text('{"timesteps": 12')  # cut short
    for resume in (False, True):
        with pytest.raises(CorruptRunFile, match=r"state\.json \(the run's progress\) is corrupt: .*pass --force to delete the run") as e:
            prepare_run_dir(run, resume=resume, force=False)
        assert str(run / "state.json") in str(e.value) and "--resume" not in str(e.value)  # no checkpoint to resume from
    # beside a checkpoint the message says how to continue from it
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "latest.zip").write_bytes(b"zip")
    with pytest.raises(ValueError, match=r"or, to continue from the last checkpoint .*latest\.zip \(intact\), delete .*state\.json and pass --resume"):
        prepare_run_dir(run, resume=True, force=False)
    (run / "state.json").write_text("[1, 2]")  # valid JSON, not a state
    with pytest.raises(CorruptRunFile, match="a JSON list, not an object"):
        read_run_state(run)
    assert prepare_run_dir(run, resume=False, force=True) == run and not any(run.iterdir())  # --force starts over


def test_rebuilt_state_keeps_the_evaluation_history(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"seed": 3}))
    (tmp_path / "eval.json").write_text(json.dumps([{"env_steps": 240, "success_rate": 0.5}]))
    state = rebuild_run_state(tmp_path)
    assert state == {"config": {"seed": 3}, "timesteps": 0, "evals": [{"env_steps": 240, "success_rate": 0.5}], "finished": False}
    (tmp_path / "eval.json").write_text("[{")
    with pytest.raises(CorruptRunFile, match=r"eval\.json \(the evaluation history\) is corrupt: .*delete it to resume without the history"):
        rebuild_run_state(tmp_path)


@pytest.mark.slow
def test_train_ppo_corrupt_state_then_resume_from_the_checkpoint(tmp_path):
    train_ppo = _load("train_ppo")
    kw = dict(env_id="TAC-ButtonPress-v1", method="ee_space", total_steps=240, num_envs=1, run_dir=tmp_path,
              checkpoint_every=120, eval_every=240, eval_variations=1, rollout_envs=1, eval_sampled=False)
    out = train_ppo.main(train_ppo.Args.for_task(**kw))
    state_path = out / "state.json"
    # a run cut off after its first evaluation: the checkpoint is intact, state.json is not
    (out / "final.json").unlink()
    (out / "final.zip").unlink()
    state_path.write_text(state_path.read_text()[:40])
    for resume in (False, True):
        path = re.escape(str(state_path))
        with pytest.raises(CorruptRunFile, match=rf"{path} \(the run's progress\) is corrupt: .*--force.*delete {path} and pass --resume"):
            train_ppo.main(train_ppo.Args.for_task(**kw, resume=resume))
    state_path.unlink()
    out = train_ppo.main(train_ppo.Args.for_task(**{**kw, "total_steps": 360}, resume=True))
    state = json.loads(state_path.read_text())
    assert state["finished"] and state["timesteps"] == 360
    assert [e["env_steps"] for e in state["evals"]] == [240, 360]  # the history before the loss survives
    assert json.loads((out / "final.json").read_text())["env_steps"] == 360


def test_a_run_cut_off_in_its_final_evaluation_resumes_to_finished(tmp_path):
    """Killed after the budget's last step and final.zip, before the final evaluation was
    recorded: --resume runs that evaluation (no training left) and marks the run finished."""
    train_ppo = _load("train_ppo")
    kw = dict(env_id="TAC-ButtonPress-v1", method="ee_space", total_steps=240, num_envs=1, run_dir=tmp_path,
              checkpoint_every=120, eval_every=240, eval_variations=1, rollout_envs=1, eval_sampled=False)
    out = train_ppo.main(train_ppo.Args.for_task(**kw))
    state_path = out / "state.json"
    state = json.loads(state_path.read_text())
    state["finished"], state["evals"] = False, state["evals"][:-1]
    state_path.write_text(json.dumps(state))
    (out / "final.json").unlink()
    train_ppo.main(train_ppo.Args.for_task(**kw, resume=True))
    state = json.loads(state_path.read_text())
    assert state["finished"] and [e["env_steps"] for e in state["evals"]] == [240]
    assert json.loads((out / "final.json").read_text())["env_steps"] == 240


def test_a_run_folder_is_trained_by_one_process_at_a_time(tmp_path):
    import os

    from tac_maniskill.rl.runs import RunInUse, lock_run

    run = tmp_path / "TAC-ButtonPress-v1" / "tac_manual" / "seed0"
    held = lock_run(run)
    with pytest.raises(RunInUse, match=rf"seed0 is being trained by another process \(pid {os.getpid()}; lock .*\.seed0\.lock\)"):
        lock_run(run)
    lock_run(run.parent / "seed1").close()  # another seed is another run
    held.close()
    lock_run(run).close()  # free once its holder lets go (or ends)


def test_train_ppo_refuses_a_run_another_process_is_training(tmp_path):
    import subprocess

    from tac_maniskill.rl.runs import RUN_IN_USE_EXIT, lock_run

    run = tmp_path / "TAC-ButtonPress-v1" / "tac_manual" / "seed0"
    with lock_run(run):
        done = subprocess.run([sys.executable, str(ROOT / "baselines" / "train_ppo.py"), "--env-id", "TAC-ButtonPress-v1",
                               "--method", "tac_manual", "--run-dir", str(tmp_path), "--resume"],
                              capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == RUN_IN_USE_EXIT, done.stderr[-2000:]
    assert "is being trained by another process" in done.stderr and "Traceback" not in done.stderr
    assert not (run / "state.json").exists()  # refused before it wrote anything


def test_a_grid_lane_goes_on_past_a_run_in_use(tmp_path):
    import subprocess

    fake = tmp_path / "python"  # every train_ppo call answers "in use"; the lane must still try all its runs
    fake.write_text('#!/bin/sh\ncase "$1" in baselines/train_ppo.py) echo "$@"; exit 75 ;; esac\n')
    fake.chmod(0o755)
    out = subprocess.run(["bash", str(ROOT / "benchmark" / "ppo_from_scratch.sh"), "a"], env={"PY": str(fake), "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert len(out.stdout.splitlines()) == 3 * (2 * 5 + 2 * 3) // 2
    fake.write_text('#!/bin/sh\ncase "$1" in baselines/train_ppo.py) exit 1 ;; esac\n')  # a real failure still stops it
    assert subprocess.run(["bash", str(ROOT / "benchmark" / "ppo_from_scratch.sh"), "a"], env={"PY": str(fake), "PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=60).returncode == 1
