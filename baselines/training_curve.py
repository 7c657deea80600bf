"""What a PPO run's training episodes did at each of its held-out evaluations.

    python baselines/training_curve.py --run runs/TAC-DoorOpen-v1/tac_keypoints_axes/seed0
    python baselines/training_curve.py --run results/ppo/runs/TAC-DoorOpen-v1/tac_keypoints_axes/seed0.json --out F.json

A held-out success that stays at 0 says nothing of whether the run is still learning; the
training episodes do. Per evaluation: held-out success (greedy / sampled), then the last 100
training episodes' mean return, success and best progress measures (the closest the hand came to
the object, the furthest it turned or pressed it; :mod:`tac_maniskill.rl.episode_measures`), as
``train_ppo`` records them in ``eval.json`` (``train_return``, ``train_success``, ``train_best``).
A run trained before those fields takes them from its TensorBoard log where the run folder has
one: ``rollout/ep_rew_mean`` (the same 100 episodes), and ``rollout/success`` and
``rollout/best_<measure>``, which are the means over the episodes of the last update logged at or
before the evaluation (a shorter window; such rows list the fields in ``from_log``). ``--run``
is a run folder or the record ``report.py`` keeps of a finished run (no log).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import tyro

from tac_maniskill.rl.runs import scalar_at, tensorboard_scalars, write_json


@dataclass
class Args:
    """Print a PPO run's training episodes beside its held-out evaluations."""

    run: Path
    """a train_ppo run folder (<run dir>/<env id>/<exp name>/seed<k>) or a report.py record (<out>/runs/.../seed<k>.json)"""
    out: Path | None = None
    """also write the rows as JSON here"""


def load_evals(run: Path) -> tuple[list[dict], Path | None]:
    """A run's evaluation history and its TensorBoard folder (None for a record, which has none)."""
    if run.is_dir():
        path = run / "eval.json"
        if not path.is_file():
            raise FileNotFoundError(f"{run} has no eval.json: not a train_ppo run folder, or no evaluation yet")
        return json.loads(path.read_text()), run / "tb"
    if run.suffix == ".json" and run.is_file():
        record = json.loads(run.read_text())
        if not (isinstance(record, dict) and "evals" in record):
            raise ValueError(f"{run} is not a report.py record of a run (no 'evals'); give a run folder or <out>/runs/.../seed<k>.json")
        return record["evals"], None
    raise FileNotFoundError(f"--run {run}: neither a run folder nor a record JSON")


def training_curve(evals: list[dict], tb_dir: Path | None = None) -> list[dict]:
    """One row per evaluation: ``env_steps``, ``success_rate`` (and ``success_rate_sampled``),
    ``train_return``, ``train_success``, ``train_best`` from the evaluation where it has them,
    else from the log (listed in ``from_log``)."""
    scalars = tensorboard_scalars(tb_dir, lambda t: t in ("rollout/ep_rew_mean", "rollout/success") or t.startswith("rollout/best_")) \
        if tb_dir is not None else {}

    def logged(tag: str, step: int):
        v = scalar_at(scalars.get(tag, []), step)
        return None if v is None else round(v, 4)

    rows = []
    for e in evals:
        row = {k: e[k] for k in ("env_steps", "success_rate", "success_rate_sampled", "train_return", "train_success", "train_best",
                                 "train_episodes") if k in e}
        from_log = []
        for key, tag in (("train_return", "rollout/ep_rew_mean"), ("train_success", "rollout/success")):
            if key not in row and (v := logged(tag, e["env_steps"])) is not None:
                row[key] = v
                from_log.append(key)
        if "train_best" not in row:
            best = {t.removeprefix("rollout/"): v for t in sorted(scalars) if t.startswith("rollout/best_")
                    if (v := logged(t, e["env_steps"])) is not None}
            if best:
                row["train_best"] = best
                from_log.append("train_best")
        if from_log:
            row["from_log"] = from_log
        rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    names = sorted({k for r in rows for k in r.get("train_best", {})})
    lines = ["| policy steps | held-out greedy / sampled | training return | training success | "
             + " | ".join(n.replace("best_", "best ") for n in names) + " | training columns from |",
             "|---" * (5 + len(names)) + "|"]

    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    for r in rows:
        held = f(r.get("success_rate"), ".3f") + " / " + f(r.get("success_rate_sampled"), ".3f")
        source = ("the log: " + ", ".join(r["from_log"])) if r.get("from_log") else "eval.json" if "train_return" in r else "–"
        best = [f(r.get("train_best", {}).get(n), ".3f") for n in names]
        lines.append(f"| {r['env_steps']} | {held} | {f(r.get('train_return'), '.1f')} | {f(r.get('train_success'), '.2f')} | "
                     + " | ".join(best) + f" | {source} |")
    return "\n".join(lines) + "\n"


def main(args: Args) -> list[dict]:
    evals, tb_dir = load_evals(args.run)
    rows = training_curve(evals, tb_dir)
    print(markdown(rows))
    if args.out is not None:
        write_json(args.out, {"run": str(args.run), "rows": rows})
    return rows


if __name__ == "__main__":
    main(tyro.cli(Args))
