"""training_curve.py: a run's training episodes beside its held-out evaluations, from eval.json
or, for runs trained before train_ppo recorded them, from the TensorBoard log."""

from __future__ import annotations

import json

import pytest

import training_curve


def test_rows_come_from_eval_json_and_else_from_the_last_logged_update(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    run = tmp_path / "TAC-DoorOpen-v1" / "tac_keypoints_axes" / "seed0"
    run.mkdir(parents=True)
    (run / "eval.json").write_text(json.dumps([
        {"env_steps": 100, "success_rate": 0.0, "success_rate_sampled": 0.0},  # before any update was logged
        {"env_steps": 5000, "success_rate": 0.0, "success_rate_sampled": 0.2},  # an older run: from the log
        {"env_steps": 9000, "success_rate": 0.4, "train_return": 12.5, "train_success": 0.3, "train_best": {"best_door_angle": 0.2},
         "train_episodes": 100}]))
    with SummaryWriter(str(run / "tb" / "ppo_0")) as w:
        for step, ret, success, angle in ((4800, -40.0, 0.0, 0.01), (9600, -30.0, 0.1, 0.05)):
            w.add_scalar("rollout/ep_rew_mean", ret, step)
            w.add_scalar("rollout/success", success, step)
            w.add_scalar("rollout/best_door_angle", angle, step)
            w.add_scalar("train/approx_kl", 0.01, step)  # not a training-episode measure: left out
    rows = training_curve.main(training_curve.Args(run=run, out=tmp_path / "curve.json"))
    assert rows[0] == {"env_steps": 100, "success_rate": 0.0, "success_rate_sampled": 0.0}
    assert rows[1] == {"env_steps": 5000, "success_rate": 0.0, "success_rate_sampled": 0.2, "train_return": -40.0, "train_success": 0.0,
                       "train_best": {"best_door_angle": 0.01}, "from_log": ["train_return", "train_success", "train_best"]}
    assert rows[2]["train_return"] == 12.5 and rows[2]["train_best"] == {"best_door_angle": 0.2} and "from_log" not in rows[2]
    assert json.loads((tmp_path / "curve.json").read_text())["rows"] == rows
    text = training_curve.markdown(rows)
    assert "| 5000 | 0.000 / 0.200 | -40.0 | 0.00 | 0.010 | the log: train_return, train_success, train_best |" in text
    assert "| 9000 | 0.400 / – | 12.5 | 0.30 | 0.200 | eval.json |" in text


def test_a_record_without_a_log_and_bad_paths(tmp_path):
    record = tmp_path / "seed0.json"
    record.write_text(json.dumps({"config": {}, "evals": [{"env_steps": 10, "success_rate": 1.0}]}))
    assert training_curve.main(training_curve.Args(run=record)) == [{"env_steps": 10, "success_rate": 1.0}]
    (tmp_path / "history.json").write_text(json.dumps([{"env_steps": 10}]))
    with pytest.raises(ValueError, match="not a report.py record"):
        training_curve.main(training_curve.Args(run=tmp_path / "history.json"))
    with pytest.raises(FileNotFoundError, match="has no eval.json"):
        training_curve.main(training_curve.Args(run=tmp_path))
    with pytest.raises(FileNotFoundError, match="neither a run folder nor a record JSON"):
        training_curve.main(training_curve.Args(run=tmp_path / "missing.json"))
