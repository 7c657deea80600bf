"""Convert the PPO results filed under run labels (``<method>-<provider>-init-demos+<tag>`` ...)
to runs named by their config (``train_ppo --exp-name``), once.

    python scripts/convert_results_to_exp_names.py [--results results/ppo] [--check]

``report.py`` used to parse a run's settings out of its label; it now reads them from the run's
config. This rewrites what earlier reports left under ``<results>``:

- ``runs/<env id>/<label>/seed<k>.json`` (an evaluation history) becomes
  ``runs/<env id>/<exp name>/seed<k>.json``: ``{"config": ..., "evals": <the history>}``,
  the config holding the settings the label and the commands in ``results/ppo/runs/README.md``
  and ``docs/experiments.md`` give (``converted_from``: the label);
- ``sampled/<env id>/<label>/seed<k>.json`` moves to ``sampled/<env id>/<exp name>/``;
- ``summary.json``'s rows are renamed (their numbers unchanged); ``table.md``, ``headline.md``
  and the curves are ``report.py``'s to rewrite.

Every label found must be one of :data:`LABELS` (else nothing is written and the error lists
the unknown ones); a second run finds nothing to convert. ``--check`` only says whether
anything is left to convert (exit 1 if so).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("ee_space", "tac_manual", "tac_keypoints", "tac_keypoints_axes")
#: the per-task defaults when these runs were made: priority levels and the per-process budgets
LEVELS = {"TAC-ButtonPress-v1": 1, "TAC-BlockTumble-v1": 2, "TAC-DoorOpen-v1": 2}
MINIBATCH4_BUDGET = {"TAC-ButtonPress-v1": 30_000, "TAC-BlockTumble-v1": 60_000, "TAC-DoorOpen-v1": 300_000}
CLONE_BUDGET = {"TAC-BlockTumble-v1": 60_000, "TAC-DoorOpen-v1": 50_000}
#: the earlier per-process update, with raw observations and rewards (the defaults of then)
PER_PROCESS = {"rollout_envs": 0, "minibatch_size": None, "reward_norm": False, "obs_norm": "none"}
PAPER = {"ent_coef": 0.01, "learning_rate": 2.5e-4}
#: PPO from a clone: ``--ent-coef 0 --learning-rate 5e-5``
FROM_CLONE = {**PER_PROCESS, "ent_coef": 0.0, "learning_rate": 5e-5}


def _minibatch4(method: str, keypoints: str = "descriptor", total: dict | int = MINIBATCH4_BUDGET) -> dict:
    return {"method": method, "keypoints": keypoints, **PER_PROCESS, **PAPER, "total_steps": total}


def _clone(clones: str, demos: bool, keypoints: str = "descriptor", hp: dict = FROM_CLONE, total: dict | int = CLONE_BUDGET) -> dict:
    """``clones``: the clone's path with ``{env_id}`` and ``{seed}``."""
    return {"method": "tac_keypoints_axes", "keypoints": keypoints, **hp, "total_steps": total, "init_from": clones + ".zip",
            "demos": clones + ".demos.npz" if demos else None, "demo_coef": 1.0, "demo_decay": 1.0}


#: old label -> (exp name, settings); ``{env_id}`` / ``{seed}`` in a path and a per-task dict
#: of budgets are filled in per run
LABELS: dict[str, tuple[str, dict]] = {
    **{f"{m}+minibatch4": (f"{m}_minibatch4", _minibatch4(m)) for m in METHODS},
    **{f"{m}+minibatch6": (f"{m}_minibatch6", _minibatch4(m)) for m in METHODS},
    "tac_keypoints_axes-ground_truth+minibatch4": ("tac_keypoints_axes_minibatch4_ground_truth",
                                                   _minibatch4("tac_keypoints_axes", "ground_truth")),
    "tac_keypoints_axes-ground_truth:top_center_2+minibatch4": ("tac_keypoints_axes_minibatch4_top_center_2",
                                                                _minibatch4("tac_keypoints_axes", "ground_truth:top_center_2", 40_000)),
    **{f"{m}-mb60+update120": (f"{m}_update120_minibatch60", {**_minibatch4(m, total=60_000), "minibatch_size": 60})
       for m in ("tac_manual", "tac_keypoints_axes")},
    "tac_keypoints_axes-init": ("tac_keypoints_axes_from_clone", _clone("runs/bc/clones/{env_id}_s{seed}", demos=False)),
    "tac_keypoints_axes-init-demos": ("tac_keypoints_axes_from_clone_demos", _clone("runs/bc/clones/{env_id}_s{seed}", demos=True)),
    "tac_keypoints_axes-init-demos+two_level": ("tac_keypoints_axes_from_clone_demos_two_level",
                                                _clone("runs/bc/clones2L/{env_id}_s{seed}", demos=True)),
    "tac_keypoints_axes-ground_truth:handle_top-init": ("tac_keypoints_axes_from_clone_handle_top",
                                                        _clone("runs/bc/{env_id}_single", demos=False, keypoints="ground_truth:handle_top",
                                                               hp={**PER_PROCESS, **PAPER}, total=50_000)),
}
NOTE = "converted from a history filed under a run label: the settings the label and the documented commands give"


def run_config(label: str, env_id: str, seed: int) -> dict:
    """The config of run ``seed`` of ``label`` on ``env_id``."""
    name, settings = LABELS[label]
    config = {"env_id": env_id, "exp_name": name, "seed": seed}
    for key, value in settings.items():
        value = value[env_id] if isinstance(value, dict) else value
        config[key] = value.format(env_id=env_id, seed=seed) if isinstance(value, str) and "{" in value else value
    config["priority_levels"] = LEVELS[env_id]
    return {**config, "converted_from": label, "note": NOTE}


def pending(results: Path) -> tuple[list[Path], list[Path], list[str]]:
    """(histories under labels, sampled evaluations under labels, summary rows named by labels)."""
    histories = [p for p in sorted((results / "runs").glob("*/*/seed*.json")) if isinstance(json.loads(p.read_text()), list)]
    sampled = [p for p in sorted((results / "sampled").glob("*/*/seed*.json")) if p.parent.name in LABELS]
    summary_path = results / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    rows = sorted({name for rows in summary.values() for name in rows if name in LABELS})
    return histories, sampled, rows


def convert(results: Path) -> list[str]:
    """Convert what is left under ``results``; returns one line per change."""
    histories, sampled, rows = pending(results)
    unknown = sorted({p.parent.name for p in histories + sampled} - set(LABELS))
    if unknown:
        raise ValueError(f"labels with no conversion rule: {unknown}; add them to LABELS")
    done = []
    for path in histories:
        label, env_id, seed = path.parent.name, path.parent.parent.name, int(path.stem.removeprefix("seed"))
        dest = results / "runs" / env_id / LABELS[label][0] / path.name
        if dest.exists():
            raise FileExistsError(f"{dest} exists: {path} would overwrite it")
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(json.dumps({"config": run_config(label, env_id, seed), "evals": json.loads(path.read_text())}, indent=2) + "\n")
        path.unlink()
        done.append(f"{path.relative_to(results)} -> {dest.relative_to(results)}")
    for path in sampled:
        dest = results / "sampled" / path.parent.parent.name / LABELS[path.parent.name][0] / path.name
        dest.parent.mkdir(parents=True, exist_ok=True)
        path.replace(dest)
        done.append(f"{path.relative_to(results)} -> {dest.relative_to(results)}")
    for folder in sorted({p.parent for p in histories + sampled}):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    if rows:
        path = results / "summary.json"
        summary = json.loads(path.read_text())
        summary = {env_id: {LABELS[name][0] if name in LABELS else name: row for name, row in rows_.items()} for env_id, rows_ in summary.items()}
        path.write_text(json.dumps(summary, indent=2) + "\n")
        done += [f"summary.json: {name} -> {LABELS[name][0]}" for name in rows]
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=ROOT / "results" / "ppo", help="the report's folder")
    ap.add_argument("--check", action="store_true", help="only say whether anything is left to convert (exit 1 if so)")
    args = ap.parse_args(argv)
    if args.check:
        histories, sampled, rows = pending(args.results)
        left = [str(p) for p in histories + sampled] + [f"summary.json: {name}" for name in rows]
        print("\n".join(left) if left else "nothing to convert")
        return 1 if left else 0
    done = convert(args.results)
    print("\n".join(done) if done else "nothing to convert")
    return 0


if __name__ == "__main__":
    sys.exit(main())
