"""run_archive.py: an unfinished train_ppo run saved to the tracked store survives the loss of
its run folder and resumes from its checkpoint; a committed finished run is skipped, not redone."""

from __future__ import annotations

import json
import shutil

from test_run_state import _load


def _ppo_kw(run_dir):
    return dict(env_id="TAC-ButtonPress-v1", method="ee_space", total_steps=240, num_envs=1, run_dir=run_dir,
                checkpoint_every=120, eval_every=240, eval_variations=1, rollout_envs=1, eval_sampled=False)


def test_save_then_restore_resumes_an_unfinished_run_in_a_fresh_run_dir(tmp_path):
    train_ppo, archive = _load("train_ppo"), _load("run_archive")
    runs, store = tmp_path / "runs", tmp_path / "store"
    out = train_ppo.main(train_ppo.Args.for_task(**_ppo_kw(runs)))
    # the same run cut off at 240 of 360 steps: a checkpoint and an unfinished state
    state = json.loads((out / "state.json").read_text())
    state["finished"] = False
    (out / "state.json").write_text(json.dumps(state))
    for name in ("final.json", "final.zip"):
        (out / name).unlink()
    (runs / "TAC-ButtonPress-v1" / "other" / "seed0").mkdir(parents=True)  # a folder without a run is not saved
    rel = out.relative_to(runs)

    big = runs / "reinforce_frozen" / "case" / "seed0"  # a run whose checkpoint is too large to commit
    (big / "checkpoints").mkdir(parents=True)
    (big / "state.json").write_text(json.dumps({"iteration": 3, "finished": False}))
    (big / "checkpoints" / "latest.npz").write_bytes(b"0" * (archive.MAX_FILE_BYTES + 1))

    done = archive.save(runs, store)
    assert len(done["saved"]) == 1 and done["saved"][0].startswith(f"{rel} at 240 (") and done["saved"][0].endswith(" MiB)")
    stored_tb = next((store / rel / "tb").rglob("events.out.tfevents*"))
    stored_tb.write_bytes(b"as committed")  # a second save at the same progress leaves the committed copy alone
    assert archive.save(runs, store)["unchanged"] == [f"{rel} at 240"] and stored_tb.read_bytes() == b"as committed"
    assert len(done["skipped"]) == 1 and "reinforce_frozen/case/seed0 at 3" in done["skipped"][0] and "MiB" in done["skipped"][0]
    assert not (store / "reinforce_frozen").exists() or not list((store / "reinforce_frozen").rglob("latest.*"))
    shutil.rmtree(runs / "reinforce_frozen")
    assert (store / rel / "checkpoints" / "latest.zip").exists() and list((store / rel / "tb").rglob("events.out.tfevents*"))
    assert not (store / rel / "final.zip").exists()
    shutil.rmtree(runs)  # a fresh clone: the run folders are gone

    done = archive.restore(store, runs)
    assert done["restored"] == [f"{rel} at 240"]
    out = train_ppo.main(train_ppo.Args.for_task(**{**_ppo_kw(runs), "total_steps": 360}, resume=True))
    state = json.loads((out / "state.json").read_text())
    assert state["finished"] and state["timesteps"] == 360
    assert [e["env_steps"] for e in state["evals"]] == [240, 360]

    assert archive.restore(store, runs)["kept"] == [f"{rel} (here at finished)"]  # a run further here is not rolled back
    assert archive.save(runs, store)["dropped"] == [f"{rel} (finished)"]
    assert not (store / rel).exists()


def test_a_committed_finished_run_is_skipped_by_resume(tmp_path):
    train_ppo, archive = _load("train_ppo"), _load("run_archive")
    runs, records = tmp_path / "runs", tmp_path / "records"
    config = {"env_id": "TAC-ButtonPress-v1", "method": "ee_space", "exp_name": "ee_space", "seed": 0}
    record = records / "TAC-ButtonPress-v1" / "ee_space" / "seed0.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"config": config, "evals": [{"env_steps": 240, "success_rate": 1.0}]}))
    record.with_name("seed0.final.json").write_text(json.dumps(config))  # a kept policy's metadata (report.py): no run of its own

    assert archive.restore(tmp_path / "empty_store", runs, records)["finished_markers"] == [str(runs / "TAC-ButtonPress-v1" / "ee_space" / "seed0")]
    out = train_ppo.main(train_ppo.Args.for_task(**_ppo_kw(runs), resume=True))
    assert not (out / "final.zip").exists() and not (out / "checkpoints").exists()  # nothing was trained
    assert json.loads((out / "eval.json").read_text())[0]["success_rate"] == 1.0
    assert archive.restore(tmp_path / "empty_store", runs, records)["finished_markers"] == []  # written once
