"""Gather REINFORCE keypoint runs into curves and a summary.

    python baselines/report_reinforce.py --run-dir runs/reinforce --out results/reinforce

Reads ``<run-dir>/<env id>[-<family>]/seed<k>/state.json`` (finished or not: an unfinished
run is reported at the iteration it reached, and marked so) and writes, per env id / family:
``curves_<name>.png`` (success vs iteration, mean ± std over seeds: the sampled keypoints of
the training episodes, smoothed over 5 iterations, and the greedy keypoint on the held-out test
variations), ``keypoints_<name>_seed<k>.png`` copies of each finished run's keypoint figure,
``runs/<name>/seed<k>.json`` (the run's history) and ``summary.json``
(``{name: {"seeds", "iterations", "final_eval": {mean, std, per_seed}, "wall_min", "landscape"}}``;
a case without runs under ``--run-dir`` keeps the entry and files already there).

**Where on the object a keypoint works** (runs with an ``episodes.jsonl``): every training
episode's keypoint, in the object frame, against the frozen policy's own keypoint (the
ground-truth point it was trained with, e.g. the door's ``handle_top``) on the same variation.
``landscape_<name>.png`` plots the training episodes' success by that distance, and the
sampled keypoints' mean distance per iteration by seed (falling: ψθ moving toward the point
the policy works from), with the greedy keypoint's on the held-out variations at each
evaluation; ``summary.json``'s ``landscape`` has the binned success and those distances
(:func:`keypoint_landscape`).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from tac_maniskill import assets
from tac_maniskill.assets.variations import load_variations
from tac_maniskill.tasks import task

#: distance bins (m) of a sampled keypoint from the frozen policy's own keypoint
DISTANCE_BINS = (0.0, 0.02, 0.04, 0.06, 0.08, 0.12, float("inf"))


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


def read_episodes(run: Path) -> list[dict]:
    """A run's ``episodes.jsonl``: one dict of columns per iteration ([] without the file)."""
    log = run / "episodes.jsonl"
    return [json.loads(line) for line in log.read_text().splitlines() if line] if log.exists() else []


def policy_keypoint(state: dict) -> str:
    """The name of the frozen policy's own keypoint (``policy_meta["keypoints"]``:
    ``ground_truth:<name>`` or ``jittered:<name>``)."""
    return str(state["policy_meta"]["keypoints"]).split(":", 1)[1]


def reference_points(state: dict, variations, split: str = "train") -> dict[int, np.ndarray]:
    """The frozen policy's own keypoint (:func:`policy_keypoint`) in the object frame of each
    ``split`` variation of the run's group, m."""
    cfg, name = state["config"], policy_keypoint(state)
    specs = load_variations(task(cfg["env_id"]).task, split, cfg.get("handle_family") or "default")
    out = {}
    for v in sorted(set(variations)):
        geom = assets.generate(specs[v])
        if name not in geom.keypoints:
            raise ValueError(f"the frozen policy's keypoint {name!r} is none of this task's {list(geom.keypoints)}")
        link, local = geom.keypoints[name]
        if link != geom.axes_link:
            raise ValueError(f"keypoint {name!r} is on link {link!r}, not the object frame's link {geom.axes_link!r}")
        out[v] = np.asarray(local, dtype=float)
    return out


def _binned(dist: list[float], success: list[bool]) -> list[dict]:
    dist_a, succ_a = np.asarray(dist), np.asarray(success, dtype=bool)
    bins = []
    for lo, hi in zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:]):
        inside = (dist_a >= lo) & (dist_a < hi)
        if inside.any():
            bins.append({"from_m": lo, "to_m": None if hi == float("inf") else hi, "episodes": int(inside.sum()),
                         "success": round(float(succ_a[inside].mean()), 4)})
    return bins


def held_out_distances(state: dict) -> list[dict]:
    """Per held-out evaluation that recorded its keypoints in the object frame: the greedy
    keypoints' mean distance (m) from the frozen policy's own on the test variations, and the success."""
    out = []
    for ev in state.get("evals", []):
        res = [r for r in ev.get("results", []) if r.get("point_object") is not None]
        if not res:
            continue
        ref = reference_points(state, [r["variation"] for r in res], split="test")
        d = [float(np.linalg.norm(np.asarray(r["point_object"]) - ref[r["variation"]])) for r in res]
        out.append({"iteration": ev["iteration"], "success": round(float(np.mean([r["success"] for r in res])), 4),
                    "mean_distance_m": round(float(np.mean(d)), 4), "within_2cm": round(float(np.mean(np.asarray(d) < 0.02)), 4)})
    return out


def keypoint_landscape(seeds: dict[int, tuple[dict, list[dict]]]) -> dict | None:
    """Training episodes' success by the distance (m) of their keypoint from the frozen policy's
    own, over all seeds given as ``{seed: (state, episode lines)}``; also each seed's mean
    distance per iteration, and its held-out evaluations' (:func:`held_out_distances`). None when
    no seed has logged episodes."""
    dist, success, by_iter = [], [], {}
    for k, (state, lines) in seeds.items():
        lines = [ln for ln in lines if all(p is not None for p in ln["point_object"])]
        if not lines:
            continue
        ref = reference_points(state, [v for ln in lines for v in ln["variation"]])
        by_iter[k] = []
        for ln in lines:
            d = [float(np.linalg.norm(np.asarray(p) - ref[v])) for v, p in zip(ln["variation"], ln["point_object"])]
            dist += d
            success += [bool(x) for x in ln["success"]]
            by_iter[k].append((ln["iteration"], float(np.mean(d))))
    if not dist:
        return None
    name = policy_keypoint(next(iter(seeds.values()))[0])
    held_out = {k: h for k, (state, _) in seeds.items() if (h := held_out_distances(state))}
    return {"reference": name, "episodes": len(dist), "success": round(float(np.mean(success)), 4), "by_distance": _binned(dist, success),
            "mean_distance_by_iteration": {k: [[i, round(d, 4)] for i, d in v] for k, v in by_iter.items()},
            "held_out": held_out}


def plot_landscape(name: str, land: dict, path: Path, smooth: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    labels = [f"{b['from_m'] * 100:.0f}–{b['to_m'] * 100:.0f}" if b["to_m"] is not None else f"≥{b['from_m'] * 100:.0f}"
              for b in land["by_distance"]]
    bars = left.bar(labels, [b["success"] for b in land["by_distance"]], color="tab:blue")
    for bar, b in zip(bars, land["by_distance"]):
        left.annotate(f"n={b['episodes']}", (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center", va="bottom", fontsize=7)
    left.set_xlabel(f"keypoint's distance from {land['reference']} (cm)")
    left.set_ylabel("training-episode success")
    left.set_ylim(0, 1.05)
    for k, pts in land["mean_distance_by_iteration"].items():
        it, d = np.array(pts).T
        line, = right.plot(it[len(it) - len(_smooth(d, smooth)):], _smooth(d, smooth) * 100, label=f"seed {k}")
        held = land.get("held_out", {}).get(k, [])
        if held:  # the greedy keypoint on the held-out variations
            right.plot([h["iteration"] for h in held], [h["mean_distance_m"] * 100 for h in held], "o", color=line.get_color(),
                       label=f"seed {k}, greedy, held-out")
    right.set_xlabel("iteration")
    right.xaxis.set_major_locator(plt.MaxNLocator(integer=True))
    right.set_ylabel(f"sampled keypoints' mean distance (cm, smoothed {smooth})", fontsize=8)
    right.legend(fontsize=7)
    fig.suptitle(f"{name}: where the frozen policy's keypoint works ({land['episodes']} training episodes)", fontsize=9)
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
        land = keypoint_landscape({k: (s, read_episodes(args.run_dir / name / f"seed{k}")) for k, s in seeds.items()})
        if land is not None:
            summary[name]["landscape"] = land
            plot_landscape(name, land, args.out / f"landscape_{name}.png", args.smooth)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for name, s in summary.items():
        print(f"{name}: held-out success {s['final_eval']['mean']} ({s['final_eval']['std']}) over {s['seeds']} seed(s): "
              + ", ".join(f"seed {k}: {f['success_rate']} at iteration {f['iteration']}{'' if f['finished'] else ' (unfinished)'}"
                          for k, f in s["final_eval"]["per_seed"].items()))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
