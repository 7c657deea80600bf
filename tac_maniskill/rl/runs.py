"""A training run's folder, ``<run dir>/<env id>/<exp name>/seed<k>``: its name checked, made
ready (refused, resumed or started over), and its JSON files, written atomically and read with
errors that name the file and what to do; and the scalars of its TensorBoard log."""

from __future__ import annotations


#: what a run's name (``train_ppo --exp-name``, its folder) may hold
EXP_NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.+:-]{0,79}"


def check_exp_name(name: str) -> str:
    """A run's name (``train_ppo --exp-name``): it names the run's folder, so 1-80 letters,
    digits and ``_ . + : -``, starting with a letter or digit; ``random_*`` is the report's."""
    import re

    if not re.fullmatch(EXP_NAME_PATTERN, name) or name.startswith("random_"):
        raise ValueError(f"--exp-name {name!r}: allowed 1-80 letters, digits, '_', '.', '+', ':' or '-', starting with a letter or "
                         f"digit and not with 'random_' (it names the run's folder)")
    return name


def committed_run_records(records) -> list:
    """The finished-run copies ``report.py`` keeps, ``<records>/<env id>/<exp name>/seed<k>.json``
    (not the ``seed<k>.final.json`` metadata of a kept policy beside them), sorted."""
    from pathlib import Path

    return [p for p in sorted(Path(records).glob("*/*/seed*.json")) if p.stem.removeprefix("seed").isdigit()]


class CorruptRunFile(ValueError):
    """A run directory's JSON file that cannot be read; the message names it and what to do."""


def _read_json_file(path, what: str) -> dict:
    import json
    from pathlib import Path

    try:
        data = json.loads(Path(path).read_text())
    except (ValueError, OSError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise CorruptRunFile(f"{path} ({what}) is corrupt: {e}") from None
    if not isinstance(data, dict):
        raise CorruptRunFile(f"{path} ({what}) is corrupt: a JSON {type(data).__name__}, not an object")
    return data


def read_run_state(out) -> dict:
    """A run directory's ``state.json``; a corrupt one is a :class:`CorruptRunFile` that names it and
    says what to do (``--force``, or, beside a ``train_ppo`` checkpoint, delete it and ``--resume``)."""
    from pathlib import Path

    out = Path(out)
    try:
        return _read_json_file(out / "state.json", "the run's progress")
    except CorruptRunFile as e:
        ckpt = out / "checkpoints" / "latest.zip"
        resume = (f", or, to continue from the last checkpoint {ckpt} (intact), delete {out / 'state.json'} and pass --resume "
                  f"(the step count comes from the checkpoint, the evaluation history from eval.json)") if ckpt.exists() else ""
        raise CorruptRunFile(f"{e}; pass --force to delete the run and start over{resume}") from None


def rebuild_run_state(out) -> dict:
    """The state of a ``train_ppo`` run whose ``state.json`` is gone (deleted after it was found
    corrupt), from what else the run wrote: ``config.json``, the evaluation history
    ``eval.json`` and ``final.json`` (a finished run). The step count is the checkpoint's
    (``train_ppo`` records it with the next checkpoint)."""
    import json
    from pathlib import Path

    out = Path(out)
    config = _read_json_file(out / "config.json", "the run's arguments") if (out / "config.json").exists() else {}
    evals = []
    if (out / "eval.json").exists():
        try:
            evals = json.loads((out / "eval.json").read_text())
        except ValueError as e:
            raise CorruptRunFile(f"{out / 'eval.json'} (the evaluation history) is corrupt: {e}; "
                                 "delete it to resume without the history, or pass --force to start over") from None
    final = _read_json_file(out / "final.json", "the finished run's summary") if (out / "final.json").exists() else None
    return {"config": config, "timesteps": int(final.get("env_steps", 0)) if final else 0, "evals": evals, "finished": final is not None}


#: exit status of a trainer refused because another process is training the same run (EX_TEMPFAIL)
RUN_IN_USE_EXIT = 75


class RunInUse(RuntimeError):
    """Another live process holds the run folder's lock (:func:`lock_run`); the message names it."""


def lock_run(out):
    """Hold an exclusive lock on run folder ``out`` while the returned file stays open (at most the
    process's life: the OS drops the lock when the process ends, however it ends). A second trainer
    of the same run — two grid lanes reaching one entry, a hand-started run beside a lane — is a
    :class:`RunInUse` naming the holder's pid instead of two processes writing one checkpoint.
    The lock file is ``.<seed dir>.lock`` beside the folder, so ``--force`` can delete the folder
    while holding it."""
    import fcntl
    import os
    from pathlib import Path

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    path = out.parent / f".{out.name}.lock"
    f = open(path, "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "unknown"
        f.close()
        raise RunInUse(f"{out} is being trained by another process (pid {holder}; lock {path}); "
                       "wait for it to finish or stop it first") from None
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


def prepare_run_dir(out, resume: bool, force: bool):
    """Make a run directory ready: refuse one that already holds a run (finished or not, by its
    ``state.json``) unless ``resume`` (continue it) or ``force`` (delete and start over); a
    corrupt ``state.json`` is refused unless ``force`` (:func:`read_run_state`)."""
    import shutil
    from pathlib import Path

    out = Path(out)
    state_path = out / "state.json"
    if state_path.exists() and not force:
        status = "finished" if read_run_state(out).get("finished") else "unfinished"
        if not resume:
            raise FileExistsError(f"{out} already holds a {status} run; pass --resume to continue it or --force to start over")
    if force and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_json(path, data) -> None:
    """Write JSON atomically (a temporary file, then a rename): a kill never leaves half a file."""
    import json
    from pathlib import Path

    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def tensorboard_scalars(tb_dir, keep) -> dict:
    """``{tag: [(step, value), ...]}`` (by step) of the scalar tags of a run's TensorBoard log
    (``<run>/tb``) for which ``keep(tag)`` holds. A resumed run appends new event files; where two
    of them log one tag at one step, the later file wins. ``{}`` without a log."""
    from pathlib import Path

    files = sorted(Path(tb_dir).glob("**/events.out.tfevents*"))
    if not files:
        return {}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    found: dict = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            if keep(tag):
                found.setdefault(tag, {}).update((e.step, e.value) for e in acc.Scalars(tag))
    return {tag: sorted(points.items()) for tag, points in found.items()}


def scalar_at(points, step: int):
    """The value of the last of ``points`` (``(step, value)`` pairs by step, as
    :func:`tensorboard_scalars` gives them) logged at or before ``step``; None before the first."""
    import bisect

    k = bisect.bisect_right([s for s, _ in points], step) - 1
    return float(points[k][1]) if k >= 0 else None
