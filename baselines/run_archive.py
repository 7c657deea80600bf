"""Carry unfinished training runs across clones of the repository: the run folders under ``runs/``
are not tracked, so a long grid (door PPO 1M steps, REINFORCE 1000+ iterations) would restart
from zero on every fresh checkout. ``save`` copies each unfinished run's resume point into a
tracked folder; ``restore`` puts it back and marks the runs already reported as finished, so
``benchmark/*.sh`` continues the grid instead of redoing it.

    python baselines/run_archive.py save       # runs/ -> results/unfinished/ (then commit it)
    python baselines/run_archive.py restore    # results/unfinished/ -> runs/, finished markers from results/ppo/runs/

A run is a folder with a ``state.json``: ``train_ppo`` runs (``<env id>/<exp name>/seed<k>``,
progress ``timesteps``) and ``train_keypoints_reinforce`` runs (``reinforce_frozen/<case>/seed<k>``,
progress ``iteration``). What is kept of one is its resume point: ``config.json``,
``state.json``, ``eval.json``, ``episodes.jsonl`` (REINFORCE's per-episode log), ``checkpoints/`` (the latest checkpoint and, for PPO, the reward
normaliser) and ``tb/`` (its TensorBoard log so far); a finished run is not kept (it is reported
by ``report.py`` / ``report_reinforce.py`` from its committed JSON). A torch checkpoint
(``*.pt``: REINFORCE's ψθ with its Adam state, 19 MB) is kept as its half-width compact copy
``*.carry.pt`` (9.3 MB, :mod:`tac_maniskill.rl.carry`), which ``restore`` expands back.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import tyro

from tac_maniskill.rl.carry import CARRY_SUFFIX, read_compact, write_compact
from tac_maniskill.rl.runs import committed_run_records, write_json

#: the files of a run folder that resume it ...
RESUME_FILES = ("config.json", "state.json", "eval.json", "episodes.jsonl")
#: ... and its folders, copied whole: the latest checkpoint, and the TensorBoard log so far (tens of kB)
RESUME_FOLDERS = ("checkpoints", "tb")
#: largest file kept: a PPO resume point (an MLP with its optimiser state) is ~300 kB, the compact
#: copy of a REINFORCE one (ψθ with its Adam state) 9.3 MB; a run with a bigger file is skipped and
#: named, not committed
MAX_FILE_BYTES = 10 * 2**20


def progress(state: dict) -> int:
    """A run's progress: PPO policy steps (``timesteps``) or REINFORCE ``iteration``."""
    return int(state.get("timesteps", state.get("iteration", 0)))


def _state(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "state.json").read_text())
    except (OSError, ValueError):
        return None


def unfinished_runs(run_dir: Path) -> dict[Path, dict]:
    """``{folder relative to run_dir: state}`` of every unfinished run that has a checkpoint."""
    found = {}
    for state_file in sorted(Path(run_dir).glob("**/state.json")):
        folder = state_file.parent
        state = _state(folder)
        if state is None or state.get("finished") or not any((folder / "checkpoints").glob("latest.*")):
            continue
        found[folder.relative_to(run_dir)] = state
    return found


def _atomic_copy(src: Path, dest: Path) -> None:
    """Copy so that a reader (a lane starting beside another) never sees a half-written file."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.restore-tmp")
    shutil.copy2(src, tmp)
    tmp.replace(dest)


def _copy_resume_point(src: Path, dest: Path) -> None:
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "checkpoints").mkdir(parents=True)
    for name in RESUME_FILES:
        if (src / name).exists():
            shutil.copy2(src / name, tmp / name)
    for folder in RESUME_FOLDERS:
        for f in sorted((src / folder).rglob("*")) if (src / folder).is_dir() else []:
            if not f.is_file() or ".tmp" in f.name or f.name.endswith(CARRY_SUFFIX):
                continue
            copy = tmp / f.relative_to(src)
            if f.suffix == ".pt":  # a torch checkpoint: its compact copy
                copy = copy.with_name(copy.name.removesuffix(".pt") + CARRY_SUFFIX)
                write_compact(f, copy)
            else:
                copy.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, copy)
            size = copy.stat().st_size
            if size > MAX_FILE_BYTES:
                shutil.rmtree(tmp)
                raise ValueError(f"{copy.name} is {size / 2**20:.1f} MiB, over the {MAX_FILE_BYTES // 2**20} MiB a resume point may hold")
    shutil.rmtree(dest, ignore_errors=True)
    tmp.replace(dest)


def save(run_dir: Path, store: Path) -> dict[str, list[str]]:
    """Copy every unfinished run's resume point from ``run_dir`` to ``store`` (replacing the
    stored one; one with a file over :data:`MAX_FILE_BYTES` is skipped and listed, one stored at
    the same progress is left as it is: rewriting it would only churn the committed files); drop
    stored runs that are finished in ``run_dir`` now. Returns what it did, ``saved`` entries
    with the size written."""
    run_dir, store = Path(run_dir), Path(store)
    done: dict[str, list[str]] = {"saved": [], "unchanged": [], "skipped": [], "dropped": []}
    for rel, state in unfinished_runs(run_dir).items():
        dest = store / rel
        stored = _state(dest)
        if stored is not None and progress(stored) == progress(state):
            done["unchanged"].append(f"{rel} at {progress(state)}")
            continue
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            _copy_resume_point(run_dir / rel, dest)
        except ValueError as e:  # too large to commit: say so, keep any earlier stored point
            done["skipped"].append(f"{rel} at {progress(state)}: {e}")
            continue
        size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
        done["saved"].append(f"{rel} at {progress(state)} ({size / 2**20:.1f} MiB)")
    for state_file in sorted(store.glob("**/state.json")):
        rel = state_file.parent.relative_to(store)
        local = _state(run_dir / rel)
        if local is not None and local.get("finished"):
            shutil.rmtree(state_file.parent)
            done["dropped"].append(f"{rel} (finished)")
    return done


def finished_markers(records: Path, run_dir: Path) -> list[str]:
    """For each finished PPO run committed as ``records/<env id>/<exp name>/seed<k>.json`` (by
    ``report.py``) that ``run_dir`` lacks, write its folder's ``config.json``, ``eval.json`` and a
    finished ``state.json``, so ``train_ppo --resume`` skips it instead of training it again."""
    written = []
    for path in committed_run_records(records):
        folder = Path(run_dir) / path.parts[-3] / path.parts[-2] / path.stem
        if (folder / "state.json").exists():
            continue
        run = json.loads(path.read_text())
        evals = run["evals"]
        steps = int(evals[-1]["env_steps"]) if evals else 0
        folder.mkdir(parents=True, exist_ok=True)
        write_json(folder / "config.json", run["config"])
        write_json(folder / "eval.json", evals)
        write_json(folder / "state.json", {"config": run["config"], "timesteps": steps, "evals": evals, "finished": True,
                                           "restored_from": str(path)})
        written.append(str(folder))
    return written


def restore(store: Path, run_dir: Path, records: Path | None = None) -> dict[str, list[str]]:
    """Copy each stored resume point into ``run_dir`` where the run there is missing or behind it
    (a run that got further here is left as it is); then :func:`finished_markers` from ``records``."""
    store, run_dir = Path(store), Path(run_dir)
    done: dict[str, list[str]] = {"restored": [], "kept": [], "finished_markers": []}
    for state_file in sorted(store.glob("**/state.json")):
        rel = state_file.parent.relative_to(store)
        stored, local = _state(state_file.parent), _state(run_dir / rel)
        if stored is None:
            raise ValueError(f"{state_file} is corrupt: delete {state_file.parent} or save it again")
        if local is not None and (local.get("finished") or progress(local) >= progress(stored)):
            done["kept"].append(f"{rel} (here at {'finished' if local.get('finished') else progress(local)})")
            continue
        (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        for name in RESUME_FILES:  # a stale state.json beside a newer checkpoint would mislead --resume
            (run_dir / rel / name).unlink(missing_ok=True)
        (run_dir / rel).mkdir(exist_ok=True)
        for f in state_file.parent.rglob("*"):
            if f.is_file() and f.name.endswith(CARRY_SUFFIX):  # back to the full checkpoint train_* resume from
                dest = run_dir / rel / f.relative_to(state_file.parent)
                read_compact(f, dest.with_name(f.name.removesuffix(CARRY_SUFFIX) + ".pt"))
            elif f.is_file():
                _atomic_copy(f, run_dir / rel / f.relative_to(state_file.parent))
        done["restored"].append(f"{rel} at {progress(stored)}")
    if records is not None and Path(records).exists():
        done["finished_markers"] = finished_markers(records, run_dir)
    return done


@dataclass
class Save:
    """Copy the unfinished runs' resume points into the tracked store."""

    run_dir: Path = Path("runs")
    store: Path = Path("results/unfinished")


@dataclass
class Restore:
    """Put the stored resume points back under the run dir; mark committed finished runs."""

    store: Path = Path("results/unfinished")
    run_dir: Path = Path("runs")
    records: Path = Path("results/ppo/runs")
    """report.py's committed finished PPO runs"""


def main(cmd: Union[Save, Restore]) -> dict:
    if isinstance(cmd, Save):
        done = save(cmd.run_dir, cmd.store)
    else:
        done = restore(cmd.store, cmd.run_dir, cmd.records)
    for what, items in done.items():
        print(f"{what}: {len(items)}")
        for item in items:
            print(f"  {item}")
    return done


if __name__ == "__main__":
    main(tyro.cli(Union[Save, Restore]))
