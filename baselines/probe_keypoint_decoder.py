"""Does ψθ's gradient survive REINFORCE on the door's images? A check without the simulator in the loop.

    python baselines/probe_keypoint_decoder.py --decoder-norm      # the default ψθ
    python baselines/probe_keypoint_decoder.py --no-decoder-norm   # the appendix's plain decoder

Renders the policy camera on ``--images`` training doors of a handle family, restricts the choice
to the handle's cells (as ``--object-cells`` does) and rewards a drawn cell with 1 when its
superpixel's mean 3D point lies within ``--radius`` of the ground-truth ``handle_top`` (the frozen
door policy's keypoint), else 0. Then REINFORCE as the trainer runs it (Adam at the paper's 1e-3,
``--draws`` cells per image an update, leave-one-out baseline) for ``--updates`` updates, printing
every fifth: the rewarded cells' probability, the choice's entropy against a uniform one's, the
gradient's norm and the share of the last up-block's units active. Writes the rows as JSON
with ``--out``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import gymnasium as gym
import torch
import tyro

import tac_maniskill  # noqa: F401  (registers the tasks)
from tac_maniskill.keypoints.capture import render_camera
from tac_maniskill.reinforce.keypoint_net import KeypointNet, superpixel_points
from tac_maniskill.reinforce.learned_provider import KEYPOINT_LINKS, image_to_input, object_cells_of, world_points_image
from tac_maniskill.reinforce.reinforce import reinforce_on_fixed_reward


@dataclass
class Args:
    decoder_norm: bool = True
    handle_family: str = "config_a"
    images: int = 6
    draws: int = 4
    """cells drawn per image an update (images × draws = the trainer's 24 episodes by default)"""
    updates: int = 40
    radius: float = 0.04
    """m: a cell whose point lies this close to handle_top is rewarded"""
    seed: int = 0
    out: Optional[Path] = None


def door_images(args: Args) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(images (N, 3, 128, 128), allowed cells (N, 1024), rewarded cells (N, 1024))."""
    env = gym.make("TAC-DoorOpen-v1", obs_mode="state", split="train", handle_family=args.handle_family)
    images, allowed, good = [], [], []
    for v in range(args.images):
        env.reset(seed=args.seed + v, options=dict(reconfigure=True))
        u = env.unwrapped
        cam = render_camera(u, links=KEYPOINT_LINKS["door_open"])
        points, valid = world_points_image(cam["depth"].cpu(), cam["K"].cpu(), cam["E"].cpu())
        on_handle = valid & cam["mask"].cpu()
        target = u.semantic_keypoints()[:, u.keypoint_names.index("handle_top")].cpu()
        cell_points, _ = superpixel_points(points, on_handle, torch.arange(1024)[None])
        cells = object_cells_of(on_handle)[0]
        images.append(image_to_input(cam["rgb"].cpu())[0])
        allowed.append(cells)
        good.append(cells & ((cell_points[0] - target[0]).norm(dim=-1) < args.radius))
    env.close()
    return torch.stack(images), torch.stack(allowed), torch.stack(good)


def main(args: Args) -> list[dict]:
    images, allowed, good = door_images(args)
    print(f"handle cells per image {allowed.sum(1).tolist()}, rewarded {good.sum(1).tolist()}")
    torch.manual_seed(args.seed)
    net = KeypointNet(1, decoder_norm=args.decoder_norm)
    raw = reinforce_on_fixed_reward(net, images, allowed, good, args.updates, args.draws, torch.Generator().manual_seed(args.seed + 1))
    rows = []
    for update, r in enumerate(raw):
        row = {"update": update, "reward": round(r["reward"], 3), "p_rewarded": round(r["p_rewarded"], 3), "entropy": round(r["entropy"], 3),
               "max_entropy": round(r["max_entropy"], 3), "grad_norm": float(f"{r['grad_norm']:.3e}"),
               "last_block_active": round(r["last_block_active"], 3)}
        rows.append(row)
        if update % 5 == 0 or update == args.updates - 1:
            print(row)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}, indent=1) + "\n")
    return rows


if __name__ == "__main__":
    main(tyro.cli(Args))
