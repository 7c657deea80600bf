"""How much of each keypoint part the robot hides from the task camera at reset, the image a
reset-time keypoint provider (the descriptors, ψθ) reads.

    python baselines/keypoint_occlusion.py --env-id TAC-ButtonPress-v1 --resets 400 \
        --out results/keypoints/occlusion_TAC-ButtonPress-v1.json

Resets a training policy env (the split's variations, reconfigured as in ``train_ppo``; reset
seeds 0 … resets − 1) and renders the task camera twice per reset, robot shown and robot hidden
(CPU render): per keypoint part (the object link its keypoints are on) the fraction of the
part's pixels still visible with the robot in the scene. Prints and writes the quantiles, the
smallest fraction and how many resets hid a part entirely (the resets ``TACWrapper`` draws
again, ``keypoint_redraws``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import tyro
from tqdm import tqdm

from tac_maniskill.cli import EnvId
from tac_maniskill.keypoints.capture import object_link_ids, object_mask, render_camera, set_robot_visible
from tac_maniskill.rl.envs import HOLD_STEPS, check_env_id, env_factory
from tac_maniskill.rl.runs import write_json
from tac_maniskill.tasks import ENV_IDS

QUANTILES = (0.001, 0.01, 0.05, 0.5)


@dataclass
class Args:
    """Fraction of each keypoint part the robot hides from the task camera at reset."""

    env_id: EnvId = ENV_IDS[0]
    """task id"""
    split: str = "train"
    """variation split the resets draw from: train or test"""
    resets: int = 400
    """resets to measure (seeds 0 ... resets - 1)"""
    camera: str = "base_camera"
    """the camera the keypoint providers read"""
    out: Optional[Path] = None
    """write the per-reset fractions and the summary to this JSON"""


def part_pixels(env, camera: str, links: list[str]) -> dict[str, int]:
    """Pixels of each object link in ``links`` in one render of ``camera``'s image now."""
    seg = render_camera(env, camera)["segmentation"]
    return {link: int(object_mask(seg, object_link_ids(env, [link])).sum()) for link in links}


def main(args: Args) -> dict:
    check_env_id(args.env_id)
    if args.split not in ("train", "test"):
        raise ValueError(f"--split must be train or test, got {args.split!r}")
    if args.resets < 1:
        raise ValueError(f"--resets must be >= 1, got {args.resets}")
    if args.out is not None:  # before the resets: a bad path fails now, not after them
        args.out.parent.mkdir(parents=True, exist_ok=True)
    env = env_factory(env_id=args.env_id, method="tac_keypoints_axes", split=args.split, keypoints="ground_truth",
                      hold_steps=HOLD_STEPS, priority_levels=None)()
    u = env.unwrapped
    links = list(u._keypoint_groups)
    rows = []
    for seed in tqdm(range(args.resets), desc=f"{args.env_id} resets"):
        env.reset(seed=seed)
        shown = part_pixels(u, args.camera, links)
        set_robot_visible(u, False)
        try:
            alone = part_pixels(u, args.camera, links)
        finally:
            set_robot_visible(u, True)
        rows.append({"seed": seed, "shown": shown, "alone": alone})
    env.close()
    summary = {}
    for link in links:
        frac = np.array([r["shown"][link] / r["alone"][link] if r["alone"][link] else np.nan for r in rows])
        summary[link] = {
            "min_visible_fraction": float(np.nanmin(frac)),
            "quantiles": {str(q): float(np.nanquantile(frac, q)) for q in QUANTILES},
            "resets_hiding_the_part": int((frac == 0).sum()),
            "resets_with_part_out_of_view": int(np.isnan(frac).sum()),
            "smallest_part_pixels": int(min(r["alone"][link] for r in rows)),
        }
        print(f"{link}: visible fraction min {summary[link]['min_visible_fraction']:.3f}, quantiles "
              + ", ".join(f"{q}: {v:.3f}" for q, v in summary[link]["quantiles"].items())
              + f"; hidden entirely on {summary[link]['resets_hiding_the_part']} of {args.resets} resets")
    result = {"env_id": args.env_id, "split": args.split, "resets": args.resets, "camera": args.camera, "parts": summary, "per_reset": rows}
    if args.out is not None:
        write_json(args.out, result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
