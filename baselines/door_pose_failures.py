"""Which door poses a door policy fails: held-out evaluations regrouped by each episode's door pose.

    python baselines/door_pose_failures.py --handle-family config_a \
        --evals results/reinforce/frozen_policies/door_config_a_evals/*.json --out F.json

A held-out door episode is a test variation (the handle's shape and place on the door) and a
pose drawn from its seed (``seed + 1000 k + v`` for episode k of variation v, as
``evaluate.py`` and ``evaluate_keypoints.py`` seed them): the door's distance, lateral offset and
yaw (``tac_maniskill.envs.door_open``). Each episode of the evaluations (JSONs with ``results``
of ``variation``, ``episode``, ``success``) is reset once more, unrun, to read that pose and the
ground-truth ``handle_top`` (world frame, m; the robot's base at x = −0.615 facing +x, the
camera at y = −0.30), and the failures are counted per episode and by bins of the handle's
lateral position ``handle_top_y`` (``--y-edges``), of its distance from the arm's shoulder
``reach_m`` (the Panda's second joint, 0.333 m above its base; ``--reach-edges``), and of both.
Evaluations of the same episodes by several policies fail together where the pose is what
defeats them. Writes per episode ``variation``, ``episode``, ``handle_top``, ``door_x``,
``door_yaw``, ``reach_m``, ``runs``, ``failures``, and ``bins`` (by y), ``reach_bins`` and
``cross_bins`` (reach × y).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import tyro

from tac_maniskill.rl.runs import write_json


@dataclass
class Args:
    evals: list[Path]
    """held-out door evaluations of the same family (evaluate.py / evaluate_keypoints.py JSONs)"""
    handle_family: Optional[str] = None
    """the doors' family (default: the one the first evaluation names, else simple)"""
    seed: int = 0
    """the evaluations' --seed"""
    y_edges: list[float] = field(default_factory=lambda: [0.0, 0.04])
    """bin edges of handle_top's world y, m"""
    reach_edges: list[float] = field(default_factory=lambda: [0.72, 0.76])
    """bin edges of handle_top's distance from the arm's shoulder, m"""
    out: Optional[Path] = None


def load_episodes(paths: list[Path]) -> tuple[dict, Optional[str]]:
    """``{(variation, episode): [success, ...]}`` over the evaluations, and the family they name."""
    runs: dict = {}
    families = set()
    for path in paths:
        data = json.loads(Path(path).read_text())
        if data.get("env_id") not in (None, "TAC-DoorOpen-v1") or "results" not in data:
            raise ValueError(f"{path}: not a held-out evaluation of TAC-DoorOpen-v1 (env_id {data.get('env_id')!r})")
        families.add(data.get("handle_family") or data.get("variation_group"))
        for r in data["results"]:
            runs.setdefault((int(r["variation"]), int(r.get("episode", 0))), []).append(bool(r["success"]))
    families.discard(None)
    if len(families) > 1:
        raise ValueError(f"the evaluations are of several handle families {sorted(families)}: give those of one")
    return runs, next(iter(families), None)


def episode_poses(keys, handle_family: Optional[str], seed: int = 0) -> dict:
    """``{(variation, episode): {handle_top, door_x, door_yaw, reach_m}}``: each episode's pose after its
    seeded reset; ``reach_m`` is ``handle_top``'s distance from the arm's shoulder (``panda_link2``'s origin)."""
    from tac_maniskill.rl.envs import make_policy_env

    poses = {}
    for v in sorted({v for v, _ in keys}):
        env = make_policy_env("TAC-DoorOpen-v1", "tac_keypoints_axes", split="test", variation=v,
                              keypoints="ground_truth:handle_top", handle_family=handle_family)
        for k in sorted(e for vv, e in keys if vv == v):
            env.reset(seed=seed + 1000 * k + v)
            u = env.unwrapped
            p, q = u.door.pose.p[0].tolist(), u.door.pose.q[0].tolist()
            top = u.semantic_keypoints()[0, u.keypoint_names.index("handle_top")]
            shoulder = u.agent.robot.links_map["panda_link2"].pose.p[0]
            poses[v, k] = {"handle_top": [round(c, 4) for c in top.tolist()], "door_x": round(p[0], 4),
                           "door_yaw": round(float(2 * np.arctan2(q[3], q[0])), 4),
                           "reach_m": round(float((top - shoulder).norm()), 4)}
        env.close()
    return poses


def bin_failures(episodes: list[dict], by: dict) -> list[dict]:
    """The episodes' runs and failures per cell of the bins ``by`` = ``{name: (value of an episode,
    edges)}`` (several names: their cross product; a cell is ``lo < value <= hi``, ``None`` an
    open end)."""
    import itertools

    spans = {name: list(zip([-np.inf] + edges, edges + [np.inf])) for name, (_, edges) in by.items()}
    cells = []
    for combo in itertools.product(*spans.values()):
        inside = [e for e in episodes if all(lo < value(e) <= hi for (value, _), (lo, hi) in zip(by.values(), combo))]
        n_runs, fails = sum(e["runs"] for e in inside), sum(e["failures"] for e in inside)
        cell = {name: [None if np.isinf(lo) else lo, None if np.isinf(hi) else hi] for name, (lo, hi) in zip(by, combo)}
        cells.append({**cell, "episodes": len(inside), "runs": n_runs, "failures": fails,
                      "success": round(1 - fails / n_runs, 4) if n_runs else None})
    return cells


def _span(lo, hi) -> str:
    return f"{'' if lo is None else f'> {lo:g}'}{' and ' if lo is not None and hi is not None else ''}{'' if hi is None else f'≤ {hi:g}'}"


def print_bins(cells: list[dict]) -> None:
    names = [k for k in cells[0] if k not in ("episodes", "runs", "failures", "success")]
    print("| " + " | ".join(f"{n} (m)" for n in names) + " | episodes | runs | failures | success |")
    print("|" + "---|" * (len(names) + 4))
    for c in cells:
        spans = " | ".join(_span(*c[n]) for n in names)
        print(f"| {spans} | {c['episodes']} | {c['runs']} | {c['failures']} | {'–' if c['success'] is None else format(c['success'], '.3f')} |")
    print()


def main(args: Args) -> dict:
    if not args.evals:
        raise ValueError("--evals: give at least one evaluation JSON")
    edges = sorted(args.y_edges)
    runs, named = load_episodes(args.evals)
    family = args.handle_family or named
    if named is not None and args.handle_family is not None and named != args.handle_family:
        raise ValueError(f"--handle-family {args.handle_family!r}, but the evaluations are of {named!r}")
    poses = episode_poses(runs, family, args.seed)
    episodes = [{"variation": v, "episode": k, **poses[v, k], "runs": len(s), "failures": s.count(False)}
                for (v, k), s in sorted(runs.items())]
    bins = bin_failures(episodes, {"handle_top_y": (lambda e: e["handle_top"][1], edges)})
    reach_bins = bin_failures(episodes, {"reach_m": (lambda e: e["reach_m"], sorted(args.reach_edges))})
    cross_bins = bin_failures(episodes, {"reach_m": (lambda e: e["reach_m"], sorted(args.reach_edges)),
                                         "handle_top_y": (lambda e: e["handle_top"][1], edges)})
    for table in (bins, reach_bins, cross_bins):
        print_bins(table)
    out = {"handle_family": family, "seed": args.seed, "evals": [str(p) for p in args.evals], "episodes": episodes, "bins": bins,
           "reach_bins": reach_bins, "cross_bins": cross_bins}
    if args.out is not None:
        write_json(args.out, out)
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
