"""Learn where a frozen task policy's keypoint should be, from task reward alone (REINFORCE).

    python baselines/train_keypoints_reinforce.py --env-id TAC-DoorOpen-v1 --handle-family config_a \\
        --policy runs/TAC-DoorOpen-v1/tac_keypoints_axes-ground_truth:handle_top/seed0/final.zip --seed 0
    python baselines/train_keypoints_reinforce.py --env-id TAC-BlockTumble-v1 \\
        --policy runs/TAC-BlockTumble-v1/tac_keypoints_axes-ground_truth:top_center_2/seed0/final.zip

The policy is a single-keypoint TAC (Keypoints+Axes) policy trained by ``train_ppo.py`` with
``--keypoints ground_truth:<name>``; it stays frozen. ψθ (``tac_maniskill.reinforce``) sees the
task's 128×128 policy camera at each reset and samples the keypoint's superpixel; the policy
runs the episode with that target; the return trains ψθ by REINFORCE with a baseline (paper
V-B, appendix C: Adam lr 1e-3, ×0.3 at iterations 200 and 1000, 24 episodes per iteration).
Training episodes use the family's train split; every ``--eval-every`` iterations the greedy
keypoint (most likely cell) is evaluated on the held-out test variations. The episodes run on
``--workers`` processes, each ψθ forward pass at reset is also the one its gradient comes from,
and a training episode that stops making progress ends early (``--stall-patience``; see
``tac_maniskill.reinforce.rollouts``); ``baselines/bench_reinforce.py`` times an iteration.

Writes under ``<run-dir>/<env id>[-<family>]/seed<k>/``: ``checkpoints/latest.pt`` (ψθ,
optimiser, schedule, baseline; every ``--checkpoint-every`` iterations, atomically),
``state.json`` (per-iteration mean return and sampled success, evaluations, wall time),
``episodes.jsonl`` (per iteration, each training episode's variation, cell, point in the object
frame and outcome),
``eval_checkpoints/it<NNNN>.pt`` (ψθ's weights in float16 at each held-out evaluation, with
the settings ``evaluate_keypoints.py`` and ``ship.py keypoint-net --iteration`` read, so the
best evaluation of a long run can be shipped after the run has moved on),
``tb/`` (TensorBoard), ``final.pt`` + ``final.json`` when done, and PNGs: ``curve.png``
(success vs iteration) and ``keypoints.png`` (the greedy keypoint and ψθ's heat map on test
images). ``--resume`` continues an interrupted run from its last checkpoint (at most one
checkpoint interval lost); a finished or unfinished run is not overwritten without
``--resume`` or ``--force``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch
import tyro
from tqdm import tqdm


from tac_maniskill.reinforce.keypoint_net import KeypointNet
from tac_maniskill.reinforce.learned_provider import LearnedKeypoints, image_to_input, masked_logits
from tac_maniskill.reinforce.reinforce import (
    BASELINES,
    gradient_from_sums,
    PAPER_EPISODES_PER_ITERATION,
    PAPER_LR,
    PAPER_LR_DECAY,
    PAPER_MILESTONES,
    ReturnBaseline,
    make_optimizer,
)
from tac_maniskill.reinforce.rollouts import EpisodeSpec, RolloutPool, StallStop, policy_episode, set_flat_grad
from tac_maniskill.rl.checkpoints import checkpoint_metadata
from tac_maniskill.rl.envs import make_policy_env
from tac_maniskill.rl.runs import RUN_IN_USE_EXIT, RunInUse, lock_run, prepare_run_dir, write_json
from tac_maniskill.tasks import ENV_IDS, task


@dataclass
class Args:
    env_id: str = "TAC-DoorOpen-v1"
    policy: Path = Path("assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single.zip")
    """the frozen single-keypoint task policy (SB3 zip with its run metadata)"""
    handle_family: Optional[str] = None
    """door only: the new handle family to learn keypoints for (config_a, config_b, simple, complex)"""
    iterations: int = 1200
    episodes_per_iteration: int = PAPER_EPISODES_PER_ITERATION
    lr: float = PAPER_LR
    milestones: tuple[int, ...] = PAPER_MILESTONES
    lr_decay: float = PAPER_LR_DECAY
    baseline: str = "batch"
    """batch (leave-one-out mean of the iteration), ema, or none"""
    object_cells: bool = False
    """restrict ψθ's softmax to the cells holding object pixels (segmentation); off = the paper"""
    decoder_norm: bool = True
    """per-channel GroupNorm in ψθ's up-blocks (KeypointNet); off: the appendix's plain layers,
    whose last block dies under REINFORCE (its run folder gets a -relu_decoder suffix)"""
    sampled_actions: bool = False
    """the frozen policy samples its actions (seeded per episode) instead of taking the most
    likely ones: for a policy whose greedy actions stall where sampling does not (the door's)"""
    ik_retry: bool = False
    """the tasks' ik_retry: a step the arm's CPU IK cannot solve is sent at 1/2, then 1/4 of its size
    instead of holding the arm still (tac_maniskill.envs.ik_retry; its run folder gets an -ik_retry suffix)"""
    eval_every: int = 25
    """iterations between held-out evaluations (greedy keypoint, one episode per test variation)"""
    eval_variations: int = 15
    checkpoint_every: int = 1
    workers: int = 2
    """rollout worker processes (0: episodes in this process)"""
    stall_patience: Optional[int] = None
    """end a training episode after this many policy steps without progress (0: never; default: the task's)"""
    stall_min_gain: float = 0.2
    """progress: the task's shaping potential beating its best by this much (reward units)"""
    stall_far: Optional[float] = None
    """stop a stalled episode only while the TCP is farther than this from the object (m; 0: anywhere; default: the task's)"""
    run_dir: Path = Path("runs/reinforce")
    seed: int = 0
    threads: int = 1
    resume: bool = False
    force: bool = False
    stop_at: Optional[int] = None
    """end this invocation after this iteration (checkpointed; the run stays unfinished and
    --resume continues it): how a lane takes several seeds forward side by side"""


    def __post_init__(self):
        if self.stall_patience is None and self.env_id in ENV_IDS:
            self.stall_patience = task(self.env_id).reinforce_stall_patience
        if self.stall_far is None and self.env_id in ENV_IDS:
            self.stall_far = task(self.env_id).reinforce_stall_far


def run_path(args: Args) -> Path:
    name = args.env_id + (f"-{args.handle_family}" if args.handle_family else "") + ("-object_cells" if args.object_cells else "")
    name += "-sampled_actions" if args.sampled_actions else ""
    name += "" if args.decoder_norm else "-relu_decoder"
    name += "-ik_retry" if args.ik_retry else ""
    return args.run_dir / name / f"seed{args.seed}"


def load_frozen_policy(args: Args):
    """The SB3 policy and its metadata; errors for another task or a policy that is not a
    single-keypoint TAC (Keypoints+Axes) policy."""
    if not args.policy.exists():
        raise FileNotFoundError(f"policy {args.policy} does not exist (train one with train_ppo.py --keypoints ground_truth:<name>)")
    meta = checkpoint_metadata(args.policy)
    if meta["env_id"] != args.env_id:
        raise ValueError(f"policy {args.policy} was trained on {meta['env_id']}, not {args.env_id}")
    if meta["method"] != "tac_keypoints_axes":
        raise ValueError(f"policy {args.policy} uses method {meta['method']!r}; REINFORCE needs a tac_keypoints_axes policy")
    kp = str(meta.get("keypoints", ""))
    names = kp.split(":", 1)[1].split(",") if kp.startswith(("ground_truth:", "jittered:")) else []
    if len(names) != 1:
        raise ValueError(f"policy {args.policy} was trained with keypoints {kp!r}; REINFORCE needs a single-keypoint policy "
                         "(ground_truth:<name> or jittered:<name>)")
    from stable_baselines3 import PPO

    return PPO.load(args.policy, device="cpu"), meta


def policy_keypoint(meta: dict) -> str:
    """The semantic keypoint a single-keypoint policy was trained with (its metadata's
    ``ground_truth:<name>`` or ``jittered:<name>``)."""
    return str(meta["keypoints"]).split(":", 1)[1]


def _validate(args: Args) -> None:
    if args.env_id not in ENV_IDS:
        raise ValueError(f"unknown env id {args.env_id!r}; allowed {list(ENV_IDS)}")
    if args.handle_family is not None and args.env_id != "TAC-DoorOpen-v1":
        raise ValueError(f"handle_family is only for TAC-DoorOpen-v1, not {args.env_id}")
    for name in ("iterations", "eval_every", "checkpoint_every", "eval_variations"):
        if getattr(args, name) < 1:
            raise ValueError(f"{name}={getattr(args, name)} must be >= 1")
    if args.stop_at is not None and not 1 <= args.stop_at <= args.iterations:
        raise ValueError(f"stop_at={args.stop_at}: allowed an iteration in [1, iterations={args.iterations}]")
    if args.episodes_per_iteration < 2:
        raise ValueError(f"episodes_per_iteration={args.episodes_per_iteration} must be >= 2")
    if args.baseline not in BASELINES:
        raise ValueError(f"baseline={args.baseline!r}: allowed {list(BASELINES)}")
    if args.workers < 0 or args.stall_patience < 0:
        raise ValueError(f"workers={args.workers}, stall_patience={args.stall_patience}: allowed >= 0")
    if args.stall_patience and args.stall_min_gain <= 0:
        raise ValueError(f"stall_min_gain={args.stall_min_gain}: must be > 0")
    if args.stall_far is not None and args.stall_far < 0:
        raise ValueError(f"stall_far={args.stall_far}: allowed 0 (anywhere) or a distance > 0 m")


def stall_rule(args: Args) -> Optional[StallStop]:
    return StallStop(args.stall_patience, args.stall_min_gain, args.stall_far or 0.0) if args.stall_patience else None


def pool_kwargs(args: Args) -> dict:
    """The rollout workers' arguments for a run's settings."""
    return dict(env_id=args.env_id, policy=str(args.policy), handle_family=args.handle_family, object_cells=args.object_cells,
                sampled_actions=args.sampled_actions, stall=stall_rule(args), decoder_norm=args.decoder_norm, ik_retry=args.ik_retry)


def make_pool(args: Args) -> RolloutPool:
    return RolloutPool(args.workers, threads=args.threads, **pool_kwargs(args))


def iteration_specs(args: Args, it: int) -> list[EpisodeSpec]:
    """The training episodes of iteration ``it``: reset seeds as before, and one seed per
    episode for ψθ's draw (so a resumed run draws what the uninterrupted one would)."""
    return [EpisodeSpec(seed=args.seed * 1_000_003 + it * 1000 + e, sample_seed=(args.seed * 1_000_003 + it) * 1000 + e)
            for e in range(args.episodes_per_iteration)]


def train_iteration(args: Args, pool: RolloutPool, net: KeypointNet, opt, sched, baseline: ReturnBaseline, it: int) -> dict:
    """One REINFORCE step from ``args.episodes_per_iteration`` episodes; the history entry."""
    t0 = time.perf_counter()
    res = pool.run(net, iteration_specs(args, it), mode="sample", grad=True)
    t_roll = time.perf_counter() - t0
    episodes = res.episodes
    returns = torch.tensor([e["return"] for e in episodes], dtype=torch.float64)
    a, c = baseline.affine(returns)
    n = len(episodes)
    grad = gradient_from_sums(torch.as_tensor(res.sum_rg), torch.as_tensor(res.sum_g), n, a, c)
    params = list(net.parameters())
    set_flat_grad(params, grad)
    opt.step()
    sched.step()
    logp = torch.tensor([e["logp"] for e in episodes], dtype=torch.float64)
    loss = float(-((a * returns - c) * logp).mean())
    entry = {"iteration": it + 1, "mean_return": round(float(returns.mean()), 3), "success": float(np.mean([e["success"] for e in episodes])),
             "on_object": float(np.mean([e["on_object"] for e in episodes])), "loss": round(loss, 5), "lr": opt.param_groups[0]["lr"],
             "steps": int(sum(e["steps"] for e in episodes)), "seconds": round(time.perf_counter() - t0, 2), "rollout_wall_s": round(t_roll, 2),
             "worker_s": {k: round(v, 2) for k, v in res.seconds.items()}, "worker_cpu_s": round(res.cpu_seconds, 2),
             # what the learner sees: how spread ψθ's choice still is, and the size of its step
             **{k: round(float(np.mean([e[k] for e in episodes])), 4) for k in ("entropy", "max_entropy", "p_max")},
             "grad_norm": round(float(grad.norm()), 6)}
    if args.stall_patience:
        entry["stopped"] = int(sum(e.get("stopped_at") is not None for e in episodes))
    entry["episodes"] = episode_record(episodes)
    return entry


#: the per-episode columns ``episodes.jsonl`` keeps of a training iteration
EPISODE_COLUMNS = ("variation", "cell", "on_object", "point_object", "success", "return", "steps", "stopped_at")


def episode_record(episodes: list[dict]) -> dict:
    """An iteration's training episodes, column-wise (:data:`EPISODE_COLUMNS`): which train
    variation, which cell (on the object or not), the cell's point in the object frame (m, at
    reset), the outcome: what ``report_reinforce.py`` maps where on the object a keypoint works from."""
    return {k: [round(e[k], 3) if k == "return" else e.get(k) for e in episodes] for k in EPISODE_COLUMNS}


def append_episodes(path: Path, iteration: int, record: dict) -> None:
    with path.open("a") as f:
        f.write(json.dumps({"iteration": iteration, **record}) + "\n")


def truncate_episodes(path: Path, iteration: int) -> None:
    """Drop the lines of iterations after ``iteration`` (a resumed run redoes them)."""
    if path.exists():
        lines = [line for line in path.read_text().splitlines() if line and json.loads(line)["iteration"] <= iteration]
        path.write_text("".join(line + "\n" for line in lines))


def make_env(args: Args, provider: LearnedKeypoints, split: str, variation: int | None = None):
    return make_policy_env(args.env_id, "tac_keypoints_axes", split=split, variation=variation, keypoints=provider,
                           handle_family=args.handle_family, ik_retry=args.ik_retry)


def run_episode(env, policy, provider: LearnedKeypoints, seed: int, sampled: bool = False) -> dict:
    """One episode with the frozen policy; the provider samples the keypoint at reset."""
    r = policy_episode(env, policy, seed, sampled)
    return {**r, "sample": provider.last}


def evaluate_greedy(args: Args, net: KeypointNet, policy, variations, seed: int = 0, keep_samples: bool = False,
                    truth: str | None = None) -> dict:
    """Greedy-keypoint success on held-out test variations (one episode each); with ``truth``
    (the policy's semantic keypoint name) each result also has ``distance_m``, the chosen point's
    distance from that ground-truth keypoint at reset."""
    provider = LearnedKeypoints(net, mode="greedy", object_cells=args.object_cells, truth=None if truth is None else [truth])
    results, samples = [], []
    for v in variations:
        env = make_env(args, provider, split="test", variation=v)
        r = run_episode(env, policy, provider, seed=seed + v, sampled=args.sampled_actions)
        env.close()
        results.append({"variation": int(v), "success": r["success"], "return": round(r["return"], 3), "steps": r["steps"],
                        "cell": int(r["sample"].cells[0, 0]), "on_object": bool(r["sample"].on_object[0, 0]),
                        "point": [round(float(x), 4) for x in r["sample"].points[0, 0]]})
        if truth is not None:
            results[-1]["distance_m"] = round(float((r["sample"].points[0, 0] - r["sample"].truth[0, 0]).norm()), 4)
        if keep_samples:
            samples.append(r["sample"])
    out = {"success_rate": float(np.mean([r["success"] for r in results])), "results": results}
    if keep_samples:
        out["samples"] = samples
    return out


def evaluate_pool(args: Args, pool: RolloutPool, net: KeypointNet, variations, seed: int = 0) -> dict:
    """:func:`evaluate_greedy` on the rollout workers (the same episodes: fresh env, greedy
    keypoint, seed ``seed + v``), without the images."""
    specs = [EpisodeSpec(seed=seed + int(v), sample_seed=0, split="test", variation=int(v)) for v in variations]
    res = pool.run(net, specs, mode="greedy", grad=False)
    results = [{"variation": e["variation"], "success": e["success"], "return": round(e["return"], 3), "steps": e["steps"],
                "cell": e["cell"], "on_object": e["on_object"], "point": e["point"], "point_object": e.get("point_object")}
               for e in res.episodes]
    return {"success_rate": float(np.mean([r["success"] for r in results])), "results": results}


def keypoint_net_record(args: Args, net: KeypointNet, iterations: int, half: bool = False) -> dict:
    """ψθ's weights with the settings it was trained under (what ``final.pt``, an evaluation
    checkpoint and a shipped copy hold); ``half``: the weights in float16."""
    weights = {k: v.half() if half else v for k, v in net.state_dict().items()}
    return {"net": weights, "num_keypoints": net.num_keypoints, "env_id": args.env_id, "handle_family": args.handle_family,
            "object_cells": args.object_cells, "sampled_actions": args.sampled_actions, "policy": str(args.policy),
            "iterations": iterations} | ({"ik_retry": True} if args.ik_retry else {})


def eval_checkpoint_path(run: Path, iteration: int) -> Path:
    """Where a run keeps ψθ as it was evaluated at ``iteration``."""
    return Path(run) / "eval_checkpoints" / f"it{iteration:04d}.pt"


def save_checkpoint(path: Path, net, opt, sched, baseline: ReturnBaseline, iteration: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(), "baseline": baseline.state_dict(),
                "iteration": iteration, "num_keypoints": net.num_keypoints}, tmp)
    tmp.replace(path)


def plot_curve(state: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h["iteration"] for h in state["history"]]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(it, [h["success"] for h in state["history"]], label="sampled keypoints (train)", alpha=0.7)
    if state["evals"]:
        ax.plot([e["iteration"] for e in state["evals"]], [e["success_rate"] for e in state["evals"]], "o-", label="greedy keypoint (held-out)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("success")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    spread = [(h["iteration"], h["max_entropy"] - h["entropy"]) for h in state["history"] if "entropy" in h]
    if spread:  # how far ψθ's choice is from uniform: flat at 0 = nothing learned (or a dead network)
        right = ax.twinx()
        right.plot(*zip(*spread), color="grey", lw=0.8, label="uniform − ψθ entropy (nats)")
        right.set_ylabel("entropy below uniform (nats)", fontsize=7)
        right.set_ylim(bottom=0.0)
        right.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_keypoints(net: KeypointNet, samples, results, path: Path, title: str, n: int = 6, per_row: int = 6) -> None:
    """The first ``n`` test images, each over ψθ's heat map: the greedy cell (green box: the
    episode succeeded, red: it failed) and, where the samples have it, the ground-truth keypoint
    projected into the image (cyan cross) with its 3D distance from the chosen point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tac_maniskill.keypoints.geometry import PIXEL_CENTER, project, world_to_camera

    n = min(n, len(samples))
    cols = min(n, per_row)
    rows = -(-n // cols)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(2.2 * cols, 4.6 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for i in range(n):
        s, r = samples[i], results[i]
        with torch.no_grad():
            probs = masked_logits(net(image_to_input(s.rgb)), s.allowed).softmax(-1)[0, 0].reshape(32, 32)
        cy, cx = divmod(int(s.cells[0, 0]), 32)
        top, bottom = axes[2 * (i // cols), i % cols], axes[2 * (i // cols) + 1, i % cols]
        top.imshow(s.rgb[0].numpy())
        top.add_patch(plt.Rectangle((cx * 4 - 0.5, cy * 4 - 0.5), 4, 4, fill=False, lw=2, ec="lime" if r["success"] else "red"))
        label = f"v{r['variation']} {'ok' if r['success'] else 'fail'}"
        if s.truth is not None and s.K is not None:
            uv, z = project(world_to_camera(s.truth[0], s.E[0]), s.K[0])
            if z[0] > 0:
                u, v = (uv[0] - PIXEL_CENTER).tolist()  # pixel index coordinates, as imshow draws them
                top.plot([u], [v], marker="x", ms=7, mew=2, color="cyan")
                bottom.plot([(u + 0.5) / 4 - 0.5], [(v + 0.5) / 4 - 0.5], marker="x", ms=7, mew=2, color="cyan")  # 4×4-pixel cells
            label += f" {100 * float((s.points[0, 0] - s.truth[0, 0]).norm()):.1f} cm"
        top.set_title(label, fontsize=8)
        bottom.imshow(probs.numpy(), cmap="magma")
        bottom.set_title("ψθ softmax", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: Args) -> Path:
    _validate(args)
    lock = lock_run(run_path(args))  # held to the end of the run: one process trains a run folder
    try:
        return _main_locked(args)
    finally:
        lock.close()


def _main_locked(args: Args) -> Path:
    torch.set_num_threads(args.threads)
    out = prepare_run_dir(run_path(args), args.resume, args.force)
    state_path, episodes_path = out / "state.json", out / "episodes.jsonl"
    policy, meta = load_frozen_policy(args)

    torch.manual_seed(args.seed)
    net = KeypointNet(num_keypoints=1, decoder_norm=args.decoder_norm)
    opt, sched = make_optimizer(net, args.lr, args.milestones, args.lr_decay)
    baseline = ReturnBaseline(args.baseline)
    ckpt = out / "checkpoints" / "latest.pt"
    if args.resume and ckpt.exists():
        state = json.loads(state_path.read_text())
        if state.get("finished"):
            print(f"{out} is already finished ({state['iteration']} iterations)")
            return out
        c = torch.load(ckpt, weights_only=False)
        if KeypointNet.has_decoder_norm(c["net"]) != args.decoder_norm:
            raise ValueError(f"{ckpt} holds a ψθ with decoder_norm={not args.decoder_norm}; resume it with the same setting "
                             f"(--decoder-norm / --no-decoder-norm), not decoder_norm={args.decoder_norm}")
        net.load_state_dict(c["net"])
        opt.load_state_dict(c["opt"])
        sched.load_state_dict(c["sched"])
        baseline.load_state_dict(c["baseline"])
        start = c["iteration"]
        # the history may run ahead of the checkpoint after a kill: keep what the checkpoint saw
        state["history"] = [h for h in state["history"] if h["iteration"] <= start]
        state["evals"] = [e for e in state["evals"] if e["iteration"] <= start]
        truncate_episodes(episodes_path, start)
        print(f"resuming {out} at iteration {start}")
        if args.stop_at is not None and start >= args.stop_at and start < args.iterations:
            print(f"{out} is at iteration {start}, past --stop-at {args.stop_at}")
            return out
    else:
        start = 0
        state = {"config": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(args).items()},
                 "policy_meta": meta, "iteration": 0, "history": [], "evals": [], "finished": False, "wall_s": 0.0}
        write_json(state_path, state)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tb"))
    probe = make_env(args, LearnedKeypoints(net, mode="greedy", object_cells=args.object_cells), split="train", variation=0)
    if probe.action_space != policy.action_space or probe.observation_space.shape != policy.observation_space.shape:
        raise ValueError(f"policy {args.policy} acts in {policy.action_space} on observations {policy.observation_space.shape}; "
                         f"this env gives {probe.action_space} and {probe.observation_space.shape}")
    probe.close()
    title = f"{args.env_id} {args.handle_family or ''} seed {args.seed}"
    t_start = time.time() - state["wall_s"]
    pool = make_pool(args)
    end = args.iterations if args.stop_at is None else args.stop_at
    bar = tqdm(range(start, end), initial=start, total=args.iterations, desc=f"REINFORCE {title}")
    try:
        for it in bar:
            entry = train_iteration(args, pool, net, opt, sched, baseline, it)
            append_episodes(episodes_path, it + 1, entry.pop("episodes"))
            state["history"].append(entry)
            for k in ("mean_return", "success", "on_object", "loss", "lr", "seconds", "steps", "entropy", "max_entropy", "p_max", "grad_norm"):
                writer.add_scalar(f"train/{k}", entry[k], it + 1)
            bar.set_postfix(ret=entry["mean_return"], succ=entry["success"], s=entry["seconds"])
            if (it + 1) % args.eval_every == 0 or it + 1 == args.iterations:
                res = evaluate_pool(args, pool, net, range(args.eval_variations), seed=args.seed)
                state["evals"].append({"iteration": it + 1, "success_rate": res["success_rate"], "wall_s": round(time.time() - t_start, 1),
                                       "results": res["results"]})
                writer.add_scalar("eval/success_rate", res["success_rate"], it + 1)
                ev_path = eval_checkpoint_path(out, it + 1)
                ev_path.parent.mkdir(exist_ok=True)
                torch.save(keypoint_net_record(args, net, it + 1, half=True), ev_path.with_suffix(".tmp"))
                ev_path.with_suffix(".tmp").replace(ev_path)
            state["iteration"] = it + 1
            state["wall_s"] = round(time.time() - t_start, 1)
            if (it + 1) % args.checkpoint_every == 0 or it + 1 in (end, args.iterations):
                save_checkpoint(ckpt, net, opt, sched, baseline, it + 1)
                write_json(state_path, state)
                plot_curve(state, out / "curve.png", title)
    finally:
        pool.close()
    bar.close()
    writer.close()
    if state["iteration"] < args.iterations:  # --stop-at: checkpointed above, resumed later
        print(f"stopped: {out} at iteration {state['iteration']} of {args.iterations} (--resume continues it)")
        return out
    net.eval()
    final = evaluate_greedy(args, net, policy, range(args.eval_variations), seed=args.seed, keep_samples=True,
                            truth=policy_keypoint(meta))
    plot_keypoints(net, final.pop("samples"), final["results"], out / "keypoints.png", title + f": held-out success {final['success_rate']:.2f}")
    torch.save(keypoint_net_record(args, net, state["iteration"]), out / "final.pt")
    write_json(out / "final.json", {"env_id": args.env_id, "handle_family": args.handle_family, "seed": args.seed,
                                    "policy": str(args.policy), "iterations": state["iteration"], "wall_s": state["wall_s"],
                                    "eval": final})
    state["finished"] = True
    write_json(state_path, state)
    plot_curve(state, out / "curve.png", title)
    print(f"done: {out} held-out success {final['success_rate']:.2f} after {state['iteration']} iterations ({state['wall_s'] / 60:.1f} min)")
    return out


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except RunInUse as e:  # a distinct status, so that a lane can go on to its next run
        print(f"train_keypoints_reinforce: {e}", file=sys.stderr)
        sys.exit(RUN_IN_USE_EXIT)
