"""The main job (``make demo``): the whole pipeline on held-out objects.

For each task: generate the held-out test objects (procedural generators), find their keypoints
in the policy camera with the dense descriptors (``assets/descriptors/<family>.pt`` and the
family's reference image), compose the Keypoints+Axes controllers chosen by the shipped PPO
policy (``assets/policies/<env id>_tac_keypoints_axes.zip``) and roll it out. A task without a
shipped policy falls back to the scripted TAC solver (:mod:`tac_maniskill.scripted`, ground-truth
keypoints), and the summary says so.

Outputs under ``--out``:
- ``objects.png``: a contact sheet of the generated held-out objects with their semantic keypoints;
- ``keypoints_<env id>.png``: the reference image and its pixels beside the pixels the
  descriptors found on each held-out object the policy ran on;
- ``<env id>.mp4``: one rollout video per task (the first variation);
- ``summary.json`` / ``summary.md``: success per task and variation, which policy and keypoints.

    python baselines/demo.py --out demo_output
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tyro
from tqdm import tqdm

import tac_maniskill  # noqa: F401
from tac_maniskill import assets, scripted
from tac_maniskill.assets.preview import render_preview
from tac_maniskill.assets.variations import assets_dir
from tac_maniskill.rl.checkpoints import checkpoint_metadata
from tac_maniskill.rl.envs import make_policy_env
from tac_maniskill.rl.evaluation import run_policy_episode
from tac_maniskill.tasks import REGISTRY

TASKS = {env_id: (t.task, t.default_group) for env_id, t in REGISTRY.items()}
METHOD = "tac_keypoints_axes"


@dataclass
class Args:
    out: Path = Path("demo_output")
    variations: list[int] = field(default_factory=lambda: [0, 1, 2])
    """held-out test variations to roll out per task"""
    seed: int = 0
    policy_dir: Path | None = None
    """where the shipped policies are (default: assets/policies)"""
    sampled_actions: bool = True
    """sample each action from the policy as in training (seeded by --seed) rather than take
    its most likely one: a memoryless greedy TAC policy can get stuck repeating one controller
    where it must alternate two (the door)"""


def shipped_policy(env_id: str, policy_dir: Path | None = None) -> Path | None:
    path = (policy_dir or assets_dir() / "policies") / f"{env_id}_{METHOD}.zip"
    return path if path.exists() else None


def _frame(env) -> np.ndarray:
    img = env.render()
    img = img.cpu().numpy() if hasattr(img, "cpu") else np.asarray(img)
    return img[0] if img.ndim == 4 else img


def policy_rollout(model, meta: dict, env_id: str, variation: int, seed: int, video: Path | None,
                   deterministic: bool = False) -> tuple[dict, dict]:
    """One episode of the shipped policy; returns the result and the keypoint sample (image, found pixels)."""
    env = make_policy_env(env_id, METHOD, split="test", variation=variation, keypoints=meta.get("keypoints", "descriptor"),
                          render_mode="rgb_array" if video is not None else None)
    frames: list = []
    if not deterministic:
        import torch

        torch.manual_seed(seed + variation)
    r = run_policy_episode(env, model, seed + variation, deterministic, on_step=(lambda: frames.append(_frame(env))) if video is not None else None)
    provider = env.tac.provider
    sample = None
    if getattr(provider, "last", None) is not None and getattr(provider, "last_images", None) is not None:
        sample = {"variation": variation, "rgb": provider.last_images["rgb"][0].cpu().numpy(),
                  "pixels": provider.last.pixels[0].cpu().numpy(), "valid": provider.last.valid[0].cpu().numpy()}
    env.close()
    if video is not None:
        import imageio

        imageio.mimwrite(video, frames, fps=10, macro_block_size=1)
    return {"variation": variation, "success": r["success"], "steps": r["steps"]}, sample


def scripted_rollout(env_id: str, variation: int, seed: int, video: Path | None) -> dict:
    config = scripted.ScriptConfig(env_id=env_id, split="test", seed=seed)
    env = scripted.make_env(config, variation, render=video is not None)
    script = scripted.SCRIPTS[scripted.TASK_OF_ENV[env_id]]()
    result = scripted.run_episode(env, script, seed=seed + variation, video=video)
    env.close()
    return {"variation": variation, **result}


def keypoint_figure(env_id: str, samples: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tac_maniskill.keypoints.capture import FAMILIES
    from tac_maniskill.keypoints.reference import load_reference

    ref = load_reference(next(name for name, fam in FAMILIES.items() if fam.env_id == env_id))
    colors = plt.cm.tab10(np.linspace(0, 1, 10))[: len(ref.names)]
    n = 1 + len(samples)
    fig, axs = plt.subplots(1, n, figsize=(2.4 * n, 2.9), squeeze=False)
    axs[0, 0].imshow(ref.image)
    axs[0, 0].scatter(ref.pixels[:, 0], ref.pixels[:, 1], c=colors, s=18, edgecolors="white", linewidths=0.5)
    axs[0, 0].set_title("reference", fontsize=8)
    for j, s in enumerate(samples, start=1):
        axs[0, j].imshow(s["rgb"])
        ok = s["valid"]
        axs[0, j].scatter(s["pixels"][ok, 0], s["pixels"][ok, 1], c=colors[ok], s=20, edgecolors="white", linewidths=0.5)
        axs[0, j].set_title(f"held-out {s['variation']}", fontsize=8)
    for ax in axs.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{env_id}: descriptor keypoints", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: Args) -> dict:
    bad = [v for v in args.variations if not 0 <= v < 15]
    if bad:
        raise ValueError(f"--variations {bad}: allowed 0..14 (the held-out test split)")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    specs = []
    for env_id, (task, group) in TASKS.items():
        for v in args.variations:
            specs.append((assets.load_variations(task, "test", group)[v], f"{env_id} test {v}"))
    render_preview([s for s, _ in specs], [t for _, t in specs], args.out / "objects.png", ncols=len(args.variations))
    summary = {}
    for env_id in tqdm(TASKS, desc="tasks"):
        policy = shipped_policy(env_id, args.policy_dir)
        results = []
        if policy is not None:
            from stable_baselines3 import PPO

            meta = checkpoint_metadata(policy)
            if meta["env_id"] != env_id or meta["method"] != METHOD:
                raise ValueError(f"{policy} holds a {meta['env_id']} {meta['method']} policy, not {env_id} {METHOD}")
            model = PPO.load(policy, device="cpu")
            samples = []
            for i, v in enumerate(tqdm(args.variations, desc=env_id, leave=False)):
                r, s = policy_rollout(model, meta, env_id, v, args.seed, args.out / f"{env_id}.mp4" if i == 0 else None,
                                      deterministic=not args.sampled_actions)
                results.append(r)
                if s is not None:
                    samples.append(s)
            if samples:
                keypoint_figure(env_id, samples, args.out / f"keypoints_{env_id}.png")
            label = (f"PPO {METHOD} ({policy.name}), {meta.get('keypoints', 'descriptor')} keypoints, "
                     f"{'sampled' if args.sampled_actions else 'most likely'} actions")
        else:
            results = [scripted_rollout(env_id, v, args.seed, args.out / f"{env_id}.mp4" if i == 0 else None)
                       for i, v in enumerate(tqdm(args.variations, desc=env_id, leave=False))]
            label = "scripted TAC (keypoints+axes, ground-truth keypoints): no shipped policy"
        summary[env_id] = {"policy": label, "success_rate": float(np.mean([r["success"] for r in results])), "results": results}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = ["| env id | policy | success | held-out variations |", "|---|---|---|---|"]
    for env_id, s in summary.items():
        lines.append(f"| {env_id} | {s['policy']} | {s['success_rate']:.2f} | {len(s['results'])} |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out} in {time.time() - t0:.0f} s")
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
