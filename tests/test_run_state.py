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
