"""Gather REINFORCE keypoint runs into curves and a summary.

    python baselines/report_reinforce.py --run-dir runs/reinforce --out results/reinforce

Reads ``<run-dir>/<env id>[-<family>]/seed<k>/state.json`` (finished or not: an unfinished
run is reported at the iteration it reached, and marked so) and writes, per env id / family:
``curves_<name>.png`` (success vs iteration, mean ± std over seeds: the sampled keypoints of
the training episodes, smoothed over 5 iterations, and the greedy keypoint on the held-out test
variations), ``keypoints_<name>_seed<k>.png`` copies of each finished run's keypoint figure,
``runs/<name>/seed<k>.json`` (the run's history) and ``summary.json``
(``{name: {"seeds", "iterations", "final_eval": {mean, std, per_seed}, "wall_min"}}``; a case
without runs under ``--run-dir`` keeps the entry and files already there).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro


@dataclass
class Args:
    run_dir: Path = Path("runs/reinforce")
    out: Path = Path("results/reinforce")
    smooth: int = 5


def load(run_dir: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = {}
    for path in sorted(run_dir.glob("*/seed*/state.json")):
        state = json.loads(path.read_text())
        if not state.get("history"):
            continue
        runs.setdefault(path.parts[-3], {})[int(path.parts[-2][4:])] = state
    return runs


def _smooth(x: np.ndarray, k: int) -> np.ndarray:
    if k <= 1 or len(x) < k:
        return x
    return np.convolve(x, np.ones(k) / k, mode="valid")


def plot(name: str, seeds: dict[int, dict], path: Path, smooth: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    n = min(len(s["history"]) for s in seeds.values())
    train = np.array([_smooth(np.array([h["success"] for h in s["history"][:n]]), smooth) for s in seeds.values()])
    it = np.arange(n - train.shape[1] + 1, n + 1)  # the smoothed curve ends at the last iteration
    m, sd = train.mean(0), train.std(0)
    ax.plot(it, m, label=f"sampled keypoints, train (smoothed {smooth})")
    ax.fill_between(it, m - sd, m + sd, alpha=0.2)
    common = sorted(set.intersection(*[{e["iteration"] for e in s["evals"]} for s in seeds.values()])) if seeds else []
    if common:
        ev = np.array([[next(e["success_rate"] for e in s["evals"] if e["iteration"] == i) for i in common] for s in seeds.values()])
        ax.errorbar(common, ev.mean(0), yerr=ev.std(0), fmt="o-", capsize=2, label="greedy keypoint, held-out test")
    ax.set_xlabel("iteration (24 episodes each)")
    ax.set_ylabel("success")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{name}: {len(seeds)} seed(s)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(args: Args) -> dict:
    runs = load(args.run_dir)
    if not runs:
        raise FileNotFoundError(f"no REINFORCE runs with a history under {args.run_dir}")
    args.out.mkdir(parents=True, exist_ok=True)
    committed = args.out / "summary.json"
    # a case with no run under --run-dir (a fresh clone before run_archive.py restore) keeps its committed entry
    summary = {k: v for k, v in json.loads(committed.read_text()).items() if k not in runs} if committed.exists() else {}
    for name, seeds in runs.items():
        plot(name, seeds, args.out / f"curves_{name}.png", args.smooth)
        for stale in set((args.out / "runs" / name).glob("seed*.json")) - {args.out / "runs" / name / f"seed{k}.json" for k in seeds}:
            stale.unlink()  # a seed whose run is no longer under --run-dir
        finals = {}
        for k, s in seeds.items():
            dest = args.out / "runs" / name / f"seed{k}.json"
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_text(json.dumps({"history": s["history"], "evals": s["evals"], "finished": s["finished"],
                                        "iteration": s["iteration"], "wall_s": s["wall_s"]}, indent=1) + "\n")
            run = args.run_dir / name / f"seed{k}"
            if s["finished"]:
                final = json.loads((run / "final.json").read_text())["eval"]["success_rate"]
                shutil.copy(run / "keypoints.png", args.out / f"keypoints_{name}_seed{k}.png")
            else:
                final = s["evals"][-1]["success_rate"] if s["evals"] else None
            finals[k] = {"success_rate": final, "iteration": s["iteration"], "finished": s["finished"], "wall_min": round(s["wall_s"] / 60, 1)}
        vals = [f["success_rate"] for f in finals.values() if f["success_rate"] is not None]
        summary[name] = {"seeds": len(seeds), "final_eval": {"mean": round(float(np.mean(vals)), 4) if vals else None,
                                                              "std": round(float(np.std(vals)), 4) if vals else None, "per_seed": finals}}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for name, s in summary.items():
        print(f"{name}: held-out success {s['final_eval']['mean']} ({s['final_eval']['std']}) over {s['seeds']} seed(s): "
              + ", ".join(f"seed {k}: {f['success_rate']} at iteration {f['iteration']}{'' if f['finished'] else ' (unfinished)'}"
                          for k, f in s["final_eval"]["per_seed"].items()))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
