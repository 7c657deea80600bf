"""Training throughput of train_ppo end to end next to the simulator's floor, per task and method.

    python baselines/bench_training.py --out results/bench_training.json

For each task and method, in one process:

1. ``train_ppo`` from scratch for ``--updates`` PPO updates (the default update: 2400 samples,
   door 4800) on one CPU env process, with one held-out evaluation (15 variations, greedy and
   sampled) at the end, recording the ``pd_ee_delta_pose`` actions sent to the simulator
   (``train_ppo --record-actions``). The run's ``state.json`` gives the wall time by phase:
   rollouts (env steps, policy forward passes, the TAC wrapper), updates, the evaluation,
   checkpoints.
2. ``replay_action_log``: the bare task (same kwargs, same resets and reconfigurations) steps exactly
   those actions: the physics and IK the run asked for, with no policy, wrapper or learner —
   the floor on this machine.

Reported per task and method (JSON ``{env_id: {method: {...}}}``), in this process's CPU
seconds, which other jobs on the cores do not inflate (the ``wall_*`` twins in wall seconds):
``policy_steps_per_s`` — end to end for a run of the task's default budget and evaluation
schedule (``train_ppo.DEFAULT_BUDGET``, ``train_ppo.default_eval_every``), from the measured
training rate (rollouts + updates + checkpoints) and the measured evaluations (the run
evaluates twice: the first builds the evaluation envs, the second reuses them, as every later
one does); ``replay_steps_per_s``; ``ratio`` = the first / the second (goal >= 0.6);
``eval_share`` — the evaluations' share of that run's time (goal <= 0.10); and the measured
parts (``measured``). An evaluation of an untrained policy runs every episode to its time limit,
so ``eval_share`` is the share early in a run; a policy that succeeds ends episodes sooner.
"""

from __future__ import annotations

import json
import platform
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import tyro

import train_ppo
from tac_maniskill.cli import EnvId, Method, check_choices
from tac_maniskill.rl.envs import METHODS, replay_action_log
from tac_maniskill.rl.presets import PAPER_PPO, PAPER_ROLLOUT_ENVS
from tac_maniskill.tasks import ENV_IDS


@dataclass
class Args:
    """Policy steps/s of train_ppo end to end beside the bare simulator replaying its actions."""

    out: Path = Path("results/bench_training.json")
    env_ids: list[EnvId] = field(default_factory=lambda: list(ENV_IDS))
    methods: list[Method] = field(default_factory=lambda: list(METHODS))
    updates: int = 1
    """PPO updates per measurement (each n_steps x 20 policy steps)"""
    seed: int = 0


def _projection(budget: int, steps: int, train_s: float, first_eval_s: float, later_eval_s: float, n_evals: int) -> tuple[float, float]:
    """(policy steps/s, evaluation share) of a run of ``budget`` steps with ``n_evals``
    evaluations: the first builds the evaluation envs, the later ones reuse them."""
    evals = first_eval_s + (n_evals - 1) * later_eval_s
    run_s = budget * train_s / steps + evals
    return budget / run_s, evals / run_s


def bench_one(env_id: str, method: str, updates: int, seed: int, work: Path) -> dict:
    steps = PAPER_PPO[env_id].n_steps * PAPER_ROLLOUT_ENVS * updates
    log_path = work / f"{env_id}_{method}.npz"
    # two evaluations, half-way and at the end: the first builds the evaluation envs, the second reuses them
    args = train_ppo.Args.for_task(env_id, method=method, seed=seed, total_steps=steps, num_envs=1, run_dir=work, eval_every=steps // 2,
                          checkpoint_every=steps, record_actions=log_path, force=True)
    t = time.perf_counter()
    out = train_ppo.main(args)
    wall = time.perf_counter() - t
    state = json.loads((out / "state.json").read_text())
    timing, evals = state["timing"], state["evals"]
    replay_s, replay_cpu_s, replay_steps = replay_action_log(env_id, method, log_path)
    budget = train_ppo.DEFAULT_BUDGET[env_id]
    n_evals = budget // train_ppo.default_eval_every(budget)
    res: dict = {}
    for clock, suffix in (("wall", "_s"), ("cpu", "_cpu_s")):
        train_s = sum(timing[f"{phase}{suffix}"] for phase in ("rollout", "update", "checkpoint"))
        e2e, share = _projection(budget, steps, train_s, evals[0][f"eval{suffix}"], evals[-1][f"eval{suffix}"], n_evals)
        floor = replay_steps / (replay_s if clock == "wall" else replay_cpu_s)
        prefix = "" if clock == "cpu" else "wall_"
        res.update({f"{prefix}policy_steps_per_s": round(e2e, 1), f"{prefix}replay_steps_per_s": round(floor, 1),
                    f"{prefix}ratio": round(e2e / floor, 3), f"{prefix}eval_share": round(share, 3)})
    res["measured"] = {
        "policy_steps": steps, "wall_s": round(wall, 1), "evaluations_in_projection": n_evals,
        **{k: round(v, 2) for k, v in timing.items()},
        "eval_s": [e["eval_s"] for e in evals], "eval_cpu_s": [e["eval_cpu_s"] for e in evals], "eval_episodes": 2 * 15,
        "replay_s": round(replay_s, 1), "replay_cpu_s": round(replay_cpu_s, 1), "replay_policy_steps": replay_steps,
    }
    return res


def main(args: Args) -> dict:
    check_choices(args)
    if args.updates < 1:
        raise ValueError(f"updates={args.updates} must be >= 1")
    results: dict = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip()}
    with tempfile.TemporaryDirectory() as tmp:
        for env_id in args.env_ids:
            for method in args.methods:
                res = bench_one(env_id, method, args.updates, args.seed, Path(tmp))
                results.setdefault(env_id, {})[method] = res
                print(f"{env_id} {method}: {res['policy_steps_per_s']} policy steps per CPU s end to end, replay {res['replay_steps_per_s']}, "
                      f"ratio {res['ratio']} (wall {res['wall_ratio']}), eval share {res['eval_share']}", flush=True)
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    main(tyro.cli(Args))
