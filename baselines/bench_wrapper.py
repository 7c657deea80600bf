"""Cost of TACWrapper per control step next to stepping the task directly, in one run.

For each task (state observations, CPU sim, one env, test variation 0) and each round, the
same seed is run three ways, interleaved so that machine noise hits all alike:

* ``wrapper``: TACWrapper over the Keypoints+Axes set, uniformly random controller choices
  (a fixed random sequence per round), ``hold_steps`` control steps per policy step;
* ``direct``: the bare task stepped with a constant ``pd_ee_delta_pose`` action (zero motion,
  the gripper at the set's default), as many control steps;
* ``replay``: the bare task stepped with the very ``pd_ee_delta_pose`` actions the wrapper sent
  (recorded in an untimed pass), so the physics (contacts, IK) is identical and the
  difference is the wrapper alone.

Reported per task: median over rounds of milliseconds per control step, ``ratio`` =
wrapper / direct (the goal is <= 1.10), ``ratio_replay`` = wrapper / replay (the wrapper's
own cost) and ``ratio_motion`` = replay / direct (what the arm's motion and contacts cost the
simulator; ``ratio`` = ``ratio_replay`` × ``ratio_motion``), plus the
same two ratios of the fastest round of each (``*_min``), which are less sensitive to other
processes competing for the CPU.

    python baselines/bench_wrapper.py --out results/bench_wrapper.json
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import torch
import tyro
from tqdm import tqdm

import tac_maniskill  # noqa: F401
from tac_maniskill.tasks import ENV_IDS as TASK_IDS
from tac_maniskill.wrapper import TACWrapper


@dataclass
class Args:
    out: Path = Path("results/bench_wrapper.json")
    rounds: int = 7
    policy_steps: int = 50
    """policy steps per round (kept below the time limit: hold_steps * policy_steps < 120)"""
    hold_steps: int = 2
    priority_levels: int = 1
    env_ids: tuple[str, ...] = TASK_IDS
    seed: int = 0


class _Recorder(gym.Wrapper):
    """Keeps the actions sent to the env (used only in the untimed pass)."""

    def __init__(self, env):
        super().__init__(env)
        self.actions: list[torch.Tensor] = []

    def step(self, action):
        self.actions.append(action.clone())
        return self.env.step(action)


def _make(env_id: str) -> gym.Env:
    return gym.make(env_id, obs_mode="state", split="test", variation=0)


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(args: Args) -> dict:
    if args.rounds < 1 or args.policy_steps < 1 or args.hold_steps < 1:
        raise ValueError("rounds, policy_steps and hold_steps must be >= 1")
    tac = {i: TACWrapper(_make(i), "keypoints+axes", priority_levels=args.priority_levels, hold_steps=args.hold_steps) for i in args.env_ids}
    rec = {i: TACWrapper(_Recorder(_make(i)), "keypoints+axes", priority_levels=args.priority_levels, hold_steps=args.hold_steps) for i in args.env_ids}
    bare = {i: _make(i) for i in args.env_ids}
    times: dict[str, dict[str, list[float]]] = {i: {"wrapper": [], "direct": [], "replay": []} for i in args.env_ids}
    for r in tqdm(range(args.rounds), desc="rounds"):
        for env_id in args.env_ids:
            seed = args.seed + r
            space = tac[env_id].action_space
            space.seed(seed)
            actions = [space.sample() for _ in range(args.policy_steps)]

            # untimed pass recording the low-level actions
            w = rec[env_id]
            w.reset(seed=seed)
            recorder = w.env
            recorder.actions.clear()
            for a in actions:
                w.step(a)
            low = list(recorder.actions)
            n = len(low)

            w = tac[env_id]
            w.reset(seed=seed)

            def run_wrapper():
                for a in actions:
                    w.step(a)

            t_w = _timed(run_wrapper)
            if int(w.unwrapped.elapsed_steps.reshape(-1)[0]) != n:
                raise RuntimeError(f"{env_id}: the timed pass took a different number of control steps than the recorded one")

            env = bare[env_id]
            env.reset(seed=seed)

            def run_replay():
                for a in low:
                    env.step(a)

            t_r = _timed(run_replay)

            const = torch.zeros(1, 7)
            const[:, 6] = tac[env_id].controllers.default_gripper
            env.reset(seed=seed)

            def run_direct():
                for _ in range(n):
                    env.step(const)

            t_d = _timed(run_direct)
            for key, t in (("wrapper", t_w), ("replay", t_r), ("direct", t_d)):
                times[env_id][key].append(1e3 * t / n)
    for d in (tac, rec, bare):
        for env in d.values():
            env.close()
    result = {}
    for env_id, t in times.items():
        w_ms, d_ms, r_ms = (statistics.median(t[k]) for k in ("wrapper", "direct", "replay"))
        result[env_id] = {
            "ratio": round(w_ms / d_ms, 3),
            "wrapper_ms": round(w_ms, 3),
            "direct_ms": round(d_ms, 3),
            "replay_ms": round(r_ms, 3),
            "ratio_replay": round(w_ms / r_ms, 3),
            "ratio_motion": round(r_ms / d_ms, 3),
            "ratio_min": round(min(t["wrapper"]) / min(t["direct"]), 3),
            "ratio_replay_min": round(min(t["wrapper"]) / min(t["replay"]), 3),
        }
    result["config"] = {
        "rounds": args.rounds,
        "policy_steps": args.policy_steps,
        "hold_steps": args.hold_steps,
        "priority_levels": args.priority_levels,
        "controllers": "keypoints+axes",
        "torch_threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    print(f"{'env id':22s} {'wrapper ms':>10s} {'direct ms':>10s} {'replay ms':>10s} {'ratio':>7s} {'vs replay':>9s} {'motion':>7s} {'ratio min':>9s} {'replay min':>10s}")
    for env_id in args.env_ids:
        r = result[env_id]
        print(
            f"{env_id:22s} {r['wrapper_ms']:10.3f} {r['direct_ms']:10.3f} {r['replay_ms']:10.3f} {r['ratio']:7.3f} "
            f"{r['ratio_replay']:9.3f} {r['ratio_motion']:7.3f} {r['ratio_min']:9.3f} {r['ratio_replay_min']:10.3f}"
        )
    print(f"(load average {result['config']['load_average_1min']} on {os.cpu_count()} CPUs)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
