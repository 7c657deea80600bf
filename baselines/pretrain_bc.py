"""Behaviour-clone a scripted TAC plan into an SB3 PPO policy (a starting point for PPO).

    python baselines/pretrain_bc.py --env-id TAC-DoorOpen-v1 --single-keypoint \\
        --episodes 40 --out runs/bc/TAC-DoorOpen-v1_single.zip
    python baselines/train_ppo.py --env-id TAC-DoorOpen-v1 --keypoints ground_truth:handle_top \\
        --init-from runs/bc/TAC-DoorOpen-v1_single.zip --run-dir runs/from_bc ...

The scripted solver of ``baselines/scripted_tac.py`` runs on ``--episodes`` train variations in
the very env a ``tac_keypoints_axes`` PPO policy trains in (``training.make_policy_env``, the
script's keypoint provider and the task's priority levels). The episodes that succeed are the
demonstrations: the policy head is fitted by maximum likelihood to the script's controller
choices (per level of the MultiDiscrete action), the value head to the demonstrations'
discounted returns (the task's PPO gamma). A memoryless policy cannot copy the script exactly
(the script's phases and its round-robin chunks of a longer plan are hidden state), and a
clone drifts into states the script never visits; ``--dagger-rounds k`` runs DAgger (Ross et
al. 2011) after the first fit: the clone, sampling its actions, runs ``--dagger-episodes`` train
episodes while the script (its phase machine following the clone's states) labels every step,
and the policy is refit on all labels so far.

Writes the SB3 ``.zip`` (load it with ``PPO.load`` or pass it to ``train_ppo --init-from``) and
``<out>.json``: demonstrations kept, action accuracy on held-out demonstration steps, per
DAgger round the clone's success while collecting, and the held-out test success of the final
policy (greedy and sampled; ``--eval-keypoints descriptor`` evaluates it with descriptor
keypoints). The scripted demonstrations are cached in ``<out>.demos.npz``, written every 50
episodes (reused when the arguments match, extended when only ``--episodes`` grew or the
collection was killed: every episode is seeded by its number, so the cached ones are the first
of the longer run; DAgger rounds are rerun). ``--policy-episodes P.zip`` adds another policy's
successful episodes, labelled with its own choices, cached the same way in ``<out>.policy.npz``.
TensorBoard logs under ``<out>.tb/``.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch
from tqdm import tqdm

import tac_maniskill  # noqa: F401  (registers the tasks)
from tac_maniskill.cli import EnvId, check_choices, task_cli
from tac_maniskill.rl.checkpoints import load_policy_weights
from tac_maniskill.rl.envs import check_env_id, check_handle_families, check_keypoints, check_variation_indices, make_policy_env
from tac_maniskill.rl.evaluation import evaluate_policy
from tac_maniskill.rl.ppo_with_demos import demo_losses, heldout_steps
from tac_maniskill.rl.presets import PAPER_PPO
from tac_maniskill.rl.runs import write_json
from tac_maniskill.scripted import ScriptConfig, run_episode, script_for
from tac_maniskill.tasks import task
from tac_maniskill.wrapper import SB3Env

METHOD = "tac_keypoints_axes"  # the scripts plan over the Keypoints+Axes set


@dataclass
class Args:
    """Behaviour-clone a scripted TAC plan into an SB3 PPO policy; the defaults are the task's presets."""

    env_id: EnvId = "TAC-DoorOpen-v1"
    single_keypoint: bool = False
    """the script's single-keypoint plan (door: ground_truth:handle_top; block: ground_truth:top_center_2)"""
    two_level_plan: bool = False
    """door: the plan whose every step fits two priority levels (TwoLevelDoorScript; with --single-keypoint --robust-plan TwoLevelRobustSingleKeypointDoorScript)"""
    robust_plan: bool = False
    """door, with --single-keypoint: the plan that takes the lever wherever the hand stops on it and grasps again (RobustSingleKeypointDoorScript)"""
    episodes: int = 40
    """scripted episodes, one per train variation 0..episodes-1 (or per --variation-ids), past the last wrapping around with new seeds (only successful ones are kept)"""
    variation_ids: tuple[int, ...] = ()
    """train variations the scripted episodes take in turn, wrapping around with new seeds (unset: all of them, 0, 1, ...)"""
    policy_episodes: Optional[Path] = None
    """an SB3 policy (.zip) whose successful episodes on the train variations outside --variation-ids (all when unset) are demonstrations too, labelled with its own choices"""
    policy_passes: int = 1
    """--policy-episodes: episodes of that policy on each of those variations (each pass with other seeds)"""
    policy_families: tuple[str, ...] = ()
    """door, --policy-episodes: the handle families the policy's episodes run on (unset: --handle-families, else the default family)"""
    policy_sampled: bool = False
    """--policy-episodes: the policy samples its actions (seeded) instead of taking its greedy ones"""
    init_from: Optional[Path] = None
    """start the fit from this SB3 policy's weights (same spaces; e.g. the --policy-episodes policy) instead of a fresh network"""
    handle_families: tuple[str, ...] = ()
    """door: episode i runs on family i mod n at train variation i div n (DAgger too); the clone is evaluated on each family (unset: default family)"""
    priority_levels: int = None  # type: ignore[assignment]  # the task's preset, filled in by __post_init__
    """controllers per step (preset: the task's, as train_ppo uses)"""
    epochs: int = 200
    batch_size: int = 256
    learning_rate: float = 1e-3
    holdout: float = 0.1
    """fraction of the demonstration episodes kept out of fitting to measure action accuracy"""
    dagger_rounds: int = 0
    """DAgger rounds after the first fit (0: plain behaviour cloning)"""
    dagger_episodes: int = 40
    """train episodes per DAgger round (variations after the demonstrations', wrapping around)"""
    eval_variations: int = 15
    """held-out test variations the cloned policy is evaluated on (0: no evaluation)"""
    keypoints: Optional[str] = None
    """keypoint provider the plan runs with and the clone sees, e.g. jittered:handle_top (unset: the script's own, ground truth)"""
    eval_keypoints: Optional[str] = None
    """keypoint provider of that evaluation, e.g. descriptor (unset: the script's own, ground truth)"""
    seed: int = 0
    threads: int = 1
    """torch intra-op threads"""
    out: Path = Path("runs/bc/policy.zip")

    def __post_init__(self):
        check_env_id(self.env_id)
        if self.priority_levels is None:
            self.priority_levels = task(self.env_id).priority_levels

    @classmethod
    def for_task(cls, env_id: str = "TAC-DoorOpen-v1", **kw) -> "Args":
        """The arguments for ``env_id`` with its presets (priority levels), ``kw`` overriding any field."""
        return cls(env_id=env_id, **kw)


def cli(argv: list[str] | None = None) -> Args:
    """The command line's arguments, with the defaults of the task its --env-id names."""
    return task_cli(Args, Args.for_task, argv, description="Behaviour-clone a scripted TAC plan into an SB3 PPO policy.",
                    default_env_id="TAC-DoorOpen-v1")


def _check(args: Args) -> None:
    check_choices(args)
    if args.priority_levels < 1:
        raise ValueError(f"--priority-levels {args.priority_levels}: must be >= 1")
    if args.dagger_rounds < 0:
        raise ValueError(f"--dagger-rounds {args.dagger_rounds}: must be >= 0")
    for name in ("episodes", "epochs", "batch_size", "dagger_episodes", "threads", "policy_passes"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} {getattr(args, name)}: must be >= 1")
    if not 0.0 <= args.holdout < 1.0:
        raise ValueError(f"--holdout {args.holdout}: allowed 0 <= holdout < 1")
    if args.learning_rate <= 0:
        raise ValueError(f"--learning-rate {args.learning_rate}: must be positive")
    for flag, value in (("--keypoints", args.keypoints), ("--eval-keypoints", args.eval_keypoints)):
        if value is not None:
            check_keypoints(value, flag)
    check_handle_families(args.env_id, args.handle_families)
    check_variation_indices(args.env_id, "train", args.handle_families, args.variation_ids, "--variation-ids")
    check_handle_families(args.env_id, args.policy_families)
    if args.policy_episodes is None:
        if args.policy_families or args.policy_sampled:
            raise ValueError("--policy-families / --policy-sampled: they set the --policy-episodes episodes; give --policy-episodes")
    elif not args.policy_episodes.is_file():
        raise FileNotFoundError(f"--policy-episodes {args.policy_episodes}: no such file (an SB3 .zip)")
    if args.init_from is not None and not args.init_from.is_file():
        raise FileNotFoundError(f"--init-from {args.init_from}: no such file (an SB3 .zip)")
    if args.out.suffix != ".zip":
        raise ValueError(f"--out {args.out}: must end in .zip (an SB3 model)")


def _script_args(args: Args) -> ScriptConfig:
    return ScriptConfig(env_id=args.env_id, single_keypoint=args.single_keypoint, two_level_plan=args.two_level_plan,
                        robust_plan=args.robust_plan)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma G_{t+1}`` over one episode (the value head's regression target)."""
    out = np.zeros(len(rewards), dtype=np.float64)
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g
        out[t] = g
    return out.astype(np.float32)


def _places(args: Args, episodes) -> list[tuple[str | None, int]]:
    """``(handle family, place in that family's sequence of episodes)`` of each episode number."""
    families = list(args.handle_families) or [None]
    return [(families[i % len(families)], i // len(families)) for i in episodes]


def episode_doors(args: Args, episodes, num_train: int | None = None) -> list[tuple[str | None, int]]:
    """``(handle family, train variation)`` of each episode number: with ``--handle-families``
    episode i is family i mod n at variation i div n, else the default family (None) at i;
    variations wrap around ``num_train``. With ``--variation-ids`` the k-th variation is the
    k-th of those (wrapping around them)."""
    return [(f, _variation(args, place, num_train)) for f, place in _places(args, episodes)]


def _variation(args: Args, place: int, num_train: int | None) -> int:
    """The train variation at ``place`` in a family's sequence: the place-th of
    ``--variation-ids``, else ``place`` itself, wrapping around them (around ``num_train``
    variations; None: no wrap)."""
    if args.variation_ids:
        return args.variation_ids[place % len(args.variation_ids)]
    return place % num_train if num_train else place


#: seed stride between passes over the train variations: a scripted episode's seed is
#: ``seed + variation + PASS_SEED_STRIDE * pass`` (pass 0: the first ``num_train`` episodes per family)
PASS_SEED_STRIDE = 1000


def demo_doors(args: Args, episodes) -> tuple[list, list[int]]:
    """The doors (:func:`episode_doors`) and seeds of the scripted episodes ``episodes``: past a
    family's last train variation the episodes wrap around to its first, each new pass with
    other seeds (the robot's start and a jittered keypoint differ), so that more episodes than
    train variations are new demonstrations, not copies."""
    from tac_maniskill.assets.variations import load_variations

    t = task(args.env_id)
    count = {f: len(load_variations(t.task, "train", f or _default_group(args.env_id))) for f in list(args.handle_families) or [None]}
    doors, seeds = [], []
    for f, place in _places(args, episodes):  # place: the episode's place in its family, not yet wrapped
        v = _variation(args, place, count[f])
        doors.append((f, v))
        seeds.append(args.seed + v + PASS_SEED_STRIDE * (place // (len(args.variation_ids) or count[f])))
    return doors, seeds


def labelled_episodes(args: Args, keypoints: str, levels: int, doors, desc: str, actor=None, keep_failures: bool = False,
                      first_episode: int = 0, seeds=None, label_with_actor: bool = False) -> dict:
    """Episodes on train ``doors`` (``(handle family or None, variation)``, :func:`episode_doors`)
    with the script labelling every step (executing its own choice, or ``actor``'s: DAgger);
    ``{"obs", "actions", "returns", "episode"}`` of the kept episodes (successful ones unless
    ``keep_failures``), numbered from ``first_episode``, and per-episode ``records`` (only the
    records when none was kept). Episode seeds: ``seeds`` (one per door), else ``seed + variation``.
    ``label_with_actor``: the labels are the choices ``actor`` executed, not the script's:
    another policy's episodes as demonstrations."""
    script_cls, _ = script_for(_script_args(args))
    script = script_cls()
    gamma = PAPER_PPO[args.env_id].gamma
    doors = list(doors)
    seeds = list(seeds) if seeds is not None else [args.seed + v for _, v in doors]
    obs, actions, returns, episode, records = [], [], [], [], []
    for (family, v), seed in zip(tqdm(doors, desc=desc), seeds):
        env = make_policy_env(args.env_id, METHOD, split="train", variation=v, keypoints=keypoints, priority_levels=levels,
                              handle_family=family)
        steps: list = []
        executed: list = []  # with label_with_actor: what the actor chose, step by step
        run_actor = actor
        if label_with_actor:
            def run_actor(o, executed=executed):
                executed.append(actor(o))
                return executed[-1]
        r = run_episode(env.tac, script, seed=seed, record=steps, actor=run_actor)
        env.close()
        records.append({"variation": int(v), "success": r["success"], "steps": r["steps"]} | ({"handle_family": family} if family else {})
                       | ({"seed": seed} if seed != args.seed + v else {})
                       | (({"policy": True} if label_with_actor else {"dagger": True}) if actor is not None else {})
                       | ({"kept": True} if keep_failures else {}))
        if not (r["success"] or keep_failures):
            continue
        obs.append(np.stack([SB3Env._unbatch(o) for o, _, _ in steps]).astype(np.float32))
        labels = [np.asarray(e).reshape(np.shape(a)) for e, (_, a, _) in zip(executed, steps)] if label_with_actor else [a for _, a, _ in steps]
        actions.append(np.asarray(labels, dtype=np.int64))
        returns.append(discounted_returns(np.asarray([rw for _, _, rw in steps]), gamma))
        episode.append(np.full(len(steps), first_episode + len(obs) - 1))
    if not obs:
        return {"records": records}
    return {"obs": np.concatenate(obs), "actions": np.concatenate(actions), "returns": np.concatenate(returns),
            "episode": np.concatenate(episode), "records": records}


def merge_episodes(data: dict, new: dict) -> dict:
    """``data`` followed by ``new`` (whose episode numbers continue ``data``'s; either may hold
    records only, when none of its episodes was kept)."""
    merged = {k: np.concatenate([d[k] for d in (data, new) if k in d]) for k in ("obs", "actions", "returns", "episode")
              if k in data or k in new}
    merged["records"] = data["records"] + new["records"]
    return merged


def collect_demos(args: Args, keypoints: str, levels: int, start: int = 0, stop: int | None = None, first_episode: int = 0) -> dict:
    """The script's episodes start..stop-1 (default: to ``--episodes``; :func:`demo_doors`): the
    kept ones, and the records of all (records only when none was kept)."""
    doors, seeds = demo_doors(args, range(start, args.episodes if stop is None else stop))
    return labelled_episodes(args, keypoints, levels, doors, f"demos {args.env_id} {start}-{start + len(doors) - 1}",
                             first_episode=first_episode, seeds=seeds)


def dagger_round(model, args: Args, keypoints: str, levels: int, round_index: int, data: dict, num_train: int) -> tuple[dict, float]:
    """One DAgger round: the policy (sampling, seeded) acts, the script labels; returns the
    aggregated data and the policy's success rate over the round's episodes."""
    start = args.episodes + round_index * args.dagger_episodes
    doors = episode_doors(args, range(start, start + args.dagger_episodes), num_train)
    torch.manual_seed(args.seed * 1000 + round_index)

    def actor(obs):
        return model.predict(SB3Env._unbatch(obs), deterministic=False)[0]

    new = labelled_episodes(args, keypoints, levels, doors, f"DAgger round {round_index + 1}", actor=actor, keep_failures=True,
                            first_episode=int(data["episode"].max()) + 1)
    return merge_episodes(data, new), float(np.mean([r["success"] for r in new["records"]]))


#: seed offset of the ``--policy-episodes`` episodes (``seed + variation + offset``), apart from the plan's passes
POLICY_SEED_OFFSET = 500


def policy_episode_doors(args: Args) -> tuple[list, list[int]]:
    """The doors (``(handle family or None, variation)``) and seeds of the ``--policy-episodes``
    episodes: ``--policy-passes`` passes over the train variations outside ``--variation-ids``
    (all of them when unset), each variation on every one of ``--policy-families`` (else
    ``--handle-families``, else the default family) in turn; pass k's seeds are
    ``seed + variation + POLICY_SEED_OFFSET + PASS_SEED_STRIDE * k``."""
    from tac_maniskill.assets.variations import load_variations

    t = task(args.env_id)
    families = list(args.policy_families or args.handle_families) or [None]
    count = {f: len(load_variations(t.task, "train", f or _default_group(args.env_id))) for f in families}
    plan_ids = set(args.variation_ids)
    doors, seeds = [], []
    for k in range(args.policy_passes):
        for v in range(max(count.values())):
            for f in families:
                if v < count[f] and v not in plan_ids:
                    doors.append((f, v))
                    seeds.append(args.seed + v + POLICY_SEED_OFFSET + PASS_SEED_STRIDE * k)
    return doors, seeds


def _file_digest(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def policy_demos(args: Args, keypoints: str, levels: int, first_episode: int) -> dict:
    """The ``--policy-episodes`` policy's episodes (:func:`policy_episode_doors`; greedy, or
    sampled with ``--policy-sampled``, torch seeded per chunk of episodes), its successful ones
    labelled with its own controller choices, numbered from ``first_episode``; cached in
    ``<out>.policy.npz`` (:func:`cached_episodes`, keyed by the policy file's digest)."""
    from stable_baselines3 import PPO

    model = PPO.load(args.policy_episodes, device="cpu")
    deterministic = not args.policy_sampled

    def actor(obs):
        return model.predict(SB3Env._unbatch(obs), deterministic=deterministic)[0]

    doors, seeds = policy_episode_doors(args)

    def collect(start, stop, first):
        torch.manual_seed(args.seed + POLICY_SEED_OFFSET + start)
        return labelled_episodes(args, keypoints, levels, doors[start:stop], f"policy episodes {args.policy_episodes.name} {start}-{stop - 1}",
                                 actor=actor, first_episode=first, seeds=seeds[start:stop], label_with_actor=True)

    # what fixes the doors and seeds but their number: more passes extend a cached collection
    key = {"env_id": args.env_id, "policy": args.policy_episodes.name, "policy_digest": _file_digest(args.policy_episodes),
           "sampled": args.policy_sampled, "families": list(args.policy_families or args.handle_families),
           "variation_ids": list(args.variation_ids), "seed": args.seed, "keypoints": keypoints, "levels": levels,
           "first_episode": first_episode, "group": _default_group(args.env_id)}
    return cached_episodes(args.out.with_suffix(".policy.npz"), key, len(doors), collect, first_episode=first_episode)


def plan_success_per_family(records: list[dict], default: str) -> dict[str, float]:
    """The scripted plan's success rate over the first-attempt episodes of each handle family
    (DAgger and ``--policy-episodes`` episodes left out; episodes without a family count as
    ``default``, the env's own group)."""
    tried: dict[str, list[bool]] = {}
    for r in records:
        if not (r.get("dagger") or r.get("policy")):
            tried.setdefault(r.get("handle_family", default), []).append(bool(r["success"]))
    return {f: round(float(np.mean(s)), 4) for f, s in tried.items()}


def _demo_key(args: Args, keypoints: str, levels: int) -> str:
    key = {"env_id": args.env_id, "keypoints": keypoints, "levels": levels, "episodes": args.episodes, "seed": args.seed}
    if args.two_level_plan:  # only when set, so caches written before the option stay valid
        key["plan"] = "two_level"
    if args.robust_plan:
        key["plan"] = "two_level_robust_single_keypoint" if args.two_level_plan else "robust_single_keypoint"
    if args.handle_families:
        key["handle_families"] = list(args.handle_families)
    if args.variation_ids:
        key["variation_ids"] = list(args.variation_ids)
    group = _default_group(args.env_id)
    if group != task(args.env_id).default_group:  # with_variation_group.py: only then, so earlier caches stay valid
        key["group"] = group
    return json.dumps(key)


def _default_group(env_id: str) -> str:
    """The variation group ``gym.make(env_id)`` makes by default in this process (another one under
    ``with_variation_group.py``)."""
    import gymnasium as gym

    kwargs = gym.spec(env_id).kwargs
    return kwargs.get("handle_family") or kwargs.get("variation_group") or task(env_id).default_group


#: scripted episodes between two writes of the demonstration cache (a killed collection resumes from the last)
CACHE_CHUNK = 50


def cached_episodes(cache: Path, key: dict, total: int, collect, first_episode: int = 0) -> dict:
    """Episodes 0..total-1 of a deterministic collection, kept in ``cache`` (``.npz``) under
    ``key``: ``collect(start, stop, first)`` labels episodes start..stop-1, numbering the kept ones
    from ``first``. The cache is read when its key (but for its episode count) equals ``key``; a
    shorter one is extended, since every episode is seeded by its own number and the cached ones
    are the first of the longer run. Written every :data:`CACHE_CHUNK` episodes, so a killed
    collection continues where it stopped."""
    data, have = None, 0
    if cache.exists():
        f = np.load(cache, allow_pickle=False)
        old = json.loads(str(f["key"]))
        cached_count = old.pop("episodes")
        if old == key and cached_count <= total:
            data = {k: f[k] for k in ("obs", "actions", "returns", "episode") if k in f}
            data["records"] = json.loads(str(f["records"]))
            have = cached_count
            if have < total:
                print(f"{cache}: {have} of the {total} episodes cached; collecting the other {total - have}")
    while have < total:
        stop = min(total, have + CACHE_CHUNK)
        first = int(data["episode"].max()) + 1 if data is not None and "episode" in data else first_episode
        more = collect(have, stop, first)
        data, have = more if data is None else merge_episodes(data, more), stop
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, key=json.dumps({**key, "episodes": have}), records=json.dumps(data["records"]),
                 **{k: data[k] for k in ("obs", "actions", "returns", "episode") if k in data})
        tmp.replace(cache)
    return data if data is not None else {"records": []}


def load_or_collect(args: Args, keypoints: str, levels: int) -> dict:
    """The scripted demonstrations of ``args``, cached in ``<out>.demos.npz``
    (:func:`cached_episodes`: reused when the arguments match, extended when only ``--episodes``
    grew or the collection was killed)."""
    key = json.loads(_demo_key(args, keypoints, levels))
    key.pop("episodes")
    demos = cached_episodes(args.out.with_suffix(".demos.npz"), key, args.episodes,
                            lambda start, stop, first: collect_demos(args, keypoints, levels, start=start, stop=stop, first_episode=first))
    if "obs" not in demos:
        raise RuntimeError(f"no scripted episode succeeded in {args.episodes} episodes on {args.env_id}: nothing to clone")
    return demos


def fit(model, demos: dict, args: Args, tag: str = "bc") -> dict:
    """Maximum likelihood on the demonstrations' actions, MSE on their returns; returns the
    held-out action accuracy (all levels right, and per level)."""
    from torch.utils.tensorboard import SummaryWriter

    policy = model.policy
    rng = np.random.default_rng(args.seed)
    is_held = heldout_steps(demos["episode"], args.seed, args.holdout, demos["records"])
    obs = torch.as_tensor(demos["obs"])
    act = torch.as_tensor(demos["actions"])
    ret = torch.as_tensor(demos["returns"])
    train_idx = np.flatnonzero(~is_held)
    opt = torch.optim.Adam(policy.parameters(), lr=args.learning_rate)
    writer = SummaryWriter(str(args.out.with_suffix(".tb")))
    policy.set_training_mode(True)
    step = 0
    for epoch in tqdm(range(args.epochs), desc="behaviour cloning"):
        for b in np.array_split(rng.permutation(train_idx), max(1, len(train_idx) // args.batch_size)):
            pi_loss, v_loss = demo_losses(policy, obs[b], act[b], ret[b])
            opt.zero_grad()
            (pi_loss + 0.5 * v_loss).backward()
            opt.step()
            if step == 0:
                initial_nll = pi_loss.item()
            step += 1
        writer.add_scalar(f"{tag}/nll", pi_loss.item(), epoch)
        writer.add_scalar(f"{tag}/value_mse", v_loss.item(), epoch)
    policy.set_training_mode(False)
    writer.close()
    stats = {"train_steps": int(len(train_idx)), "heldout_steps": int(is_held.sum()), "initial_nll": round(initial_nll, 4),
             "final_nll": round(pi_loss.item(), 4)}
    if is_held.any():
        pred = torch.as_tensor(policy.predict(demos["obs"][is_held], deterministic=True)[0])  # one batched forward pass
        right = pred.reshape(act[is_held].shape) == act[is_held]
        stats["heldout_accuracy"] = float(right.all(dim=-1).float().mean()) if right.ndim > 1 else float(right.float().mean())
        if right.ndim > 1:
            stats["heldout_accuracy_per_level"] = [round(float(x), 4) for x in right.float().mean(dim=0)]
    return stats


def main(args: Args) -> dict:
    _check(args)
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    _, keypoints = script_for(_script_args(args))
    keypoints = args.keypoints or keypoints
    levels = args.priority_levels
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    t0 = time.time()
    demos = load_or_collect(args, keypoints, levels)
    t_demos = time.time() - t0
    env = DummyVecEnv([lambda: make_policy_env(args.env_id, METHOD, split="train", variation=0, keypoints=keypoints, priority_levels=levels)])
    n_demos, n_tried, demo_steps = int(demos["episode"].max()) + 1, len(demos["records"]), int(len(demos["actions"]))
    policy_kept = None
    if args.policy_episodes is not None:
        more = policy_demos(args, keypoints, levels, first_episode=n_demos)
        policy_kept = {"kept": len(np.unique(more["episode"])) if "episode" in more else 0, "tried": len(more["records"]),
                       "steps": int(len(more.get("actions", [])))}
        demos = merge_episodes(demos, more)
    model = PPO("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0)
    if args.init_from is not None:
        load_policy_weights(model, args.init_from)
    stats = fit(model, demos, args)
    dagger = []
    if args.dagger_rounds:
        num_train = len(env.envs[0].unwrapped.specs)
        for r in range(args.dagger_rounds):
            demos, success = dagger_round(model, args, keypoints, levels, r, demos, num_train)
            stats = fit(model, demos, args, tag=f"dagger{r + 1}")
            dagger.append({"round": r + 1, "policy_success": success, "labelled_steps": int(len(demos["actions"])),
                           "heldout_accuracy": stats.get("heldout_accuracy")})
            print(f"DAgger round {r + 1}: the policy succeeded in {success:.2f} of its episodes; {len(demos['actions'])} labelled steps")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    env.close()
    out = {"env_id": args.env_id, "method": METHOD, "seed": args.seed, "keypoints": keypoints, "priority_levels": levels,
           "variation_group": _default_group(args.env_id), "handle_families": list(args.handle_families),
           "demos_kept": n_demos, "demos_tried": n_tried, "plan_success_per_family": plan_success_per_family(demos["records"], _default_group(args.env_id)),
           "demo_steps": demo_steps, **({"policy_episodes": policy_kept} if policy_kept else {}), **stats, "dagger": dagger, "collect_s": round(t_demos, 1),
           "wall_s": round(time.time() - t0, 1), "args": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()}}
    if args.eval_variations > 0:
        out["eval_keypoints"] = args.eval_keypoints or keypoints
        kw = dict(keypoints=out["eval_keypoints"], seed=args.seed, priority_levels=levels, progress=True)
        out["success_rate"] = evaluate_policy(model, args.env_id, METHOD, range(args.eval_variations), **kw)["success_rate"]
        torch.manual_seed(args.seed)
        out["success_rate_sampled"] = evaluate_policy(model, args.env_id, METHOD, range(args.eval_variations), deterministic=False, **kw)["success_rate"]
        for family in args.handle_families:  # each family's held-out doors (the ones above: the env's default family)
            torch.manual_seed(args.seed)
            out.setdefault("success_rate_sampled_per_family", {})[family] = evaluate_policy(
                model, args.env_id, METHOD, range(args.eval_variations), deterministic=False, handle_family=family, **kw)["success_rate"]
        out["wall_s"] = round(time.time() - t0, 1)
    write_json(args.out.with_suffix(".json"), out)
    print(json.dumps({k: v for k, v in out.items() if k != "args"}, indent=2))
    return out


if __name__ == "__main__":
    main(cli())
