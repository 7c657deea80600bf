"""The episodes of REINFORCE iterations, made cheap: worker processes, one ψθ pass per image, stall stops.

An iteration runs N episodes of the frozen task policy, each with the keypoint ψθ samples for
its first image, then takes one gradient step on

    L(θ) = −(1/N) Σ_n A_n log πθ(c_n | image_n),    A_n = R_n − b_n.

Three things make that cheaper than running the episodes one after the other and ψθ twice per
image (once to sample at reset, once more over the batch for the loss):

* **Workers.** :class:`RolloutPool` spreads the episodes over worker processes (one simulator
  each; :class:`RolloutWorker` is the same code in-process for ``workers=0``).
* **One ψθ pass per image.** The forward pass that samples the cell at reset keeps its graph;
  after the episode the worker back-propagates log πθ(c_n) once and adds the gradient g_n into
  two sums, Σ R_n g_n and Σ g_n. Every baseline used here is affine in the returns
  (``A_n = a R_n − c``: :meth:`~tac_maniskill.reinforce.reinforce.ReturnBaseline.affine`), so
  ∇L = −(a Σ R_n g_n − c Σ g_n) / N exactly: the sums are all the trainer needs.
* **Stall stops** (:class:`StallStop`). A training episode ends early once the task's shaping
  potential (:data:`POTENTIALS`, the potential the dense reward's shaping terms are differences
  of) has not beaten its best by ``min_gain`` for ``patience`` policy steps. Its return is
  completed with the unshaped reward (time and force penalties) per step of the stalled
  stretch for each step it skipped, i.e. scored as if it had stayed stalled to the end; ``baselines/bench_reinforce.py --check-stall`` measures how often that
  cuts an episode that would still have succeeded and how far the gradient moves.

Episodes also end at success (ManiSkill's ``terminated``), as every episode here does.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch

__all__ = ["POTENTIALS", "StallStop", "EpisodeSpec", "WorkerResult", "RolloutWorker", "RolloutPool", "policy_episode",
           "flat_grad", "set_flat_grad"]

#: The shaping potential Φ(info) of each task's dense reward: its distance / angle terms are
#: 10 × (Φ_t − Φ_{t−1}) pieces of it (``tests/test_reinforce_rollouts.py`` checks them against
#: the env's reward terms). Reward units.
POTENTIALS: dict[str, Callable[[dict], float]] = {
    "door_open": lambda i: -10.0 * i["tcp_to_handle"] + 10.0 * i["handle_angle"] + 100.0 * i["door_angle"],
    "block_tumble": lambda i: -10.0 * i["tcp_to_block"] - 10.0 * i["tumble_angle"],
}


def _scalar(x: Any) -> float:
    return float(np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x).reshape(-1)[0])


@dataclass(frozen=True)
class StallStop:
    """End an episode whose shaping potential has not beaten its best by ``min_gain`` (reward
    units: 10 per metre closer, per radian of handle or block, 100 per radian of door) for
    ``patience`` policy steps; with ``far`` > 0, only while the TCP is also farther than ``far``
    (m) from the object (``tcp_to_handle`` / ``tcp_to_block``): a hand at the object may be in a
    long stretch without shaping progress on the way to success (the door's grasp and its turn
    against the latch), a hand that stays away from it is not."""

    patience: int = 40
    min_gain: float = 0.2
    far: float = 0.0

    def __post_init__(self):
        if self.patience < 1:
            raise ValueError(f"StallStop.patience={self.patience}: allowed >= 1 policy steps")
        if self.min_gain <= 0:
            raise ValueError(f"StallStop.min_gain={self.min_gain}: must be > 0 (reward units)")
        if self.far < 0:
            raise ValueError(f"StallStop.far={self.far}: allowed 0 (no distance condition) or a distance > 0 m")


class _StallWatch:
    """Follows Φ per policy step; ``rate()``: the mean reward per step that was not shaping
    (r_t − (Φ_t − Φ_{t−1}): the time penalty, the force penalty) over the stalled stretch."""

    KEYS = ("tcp_to_handle", "handle_angle", "door_angle", "tcp_to_block", "tumble_angle")
    DISTANCES = ("tcp_to_handle", "tcp_to_block")  # m, the TCP to the object

    def __init__(self, rule: StallStop, potential: Callable[[dict], float]):
        self.rule, self.potential = rule, potential
        self.best, self.since = None, 0
        self.phi: float | None = None
        self.unshaped: list[float] = []

    def stalled(self, info: dict, reward: float = 0.0) -> bool:
        phi = _scalar(self.potential({k: _scalar(info[k]) for k in self.KEYS if k in info}))
        if self.phi is not None:
            self.unshaped = (self.unshaped + [reward - (phi - self.phi)])[-self.rule.patience:]
        self.phi = phi
        if self.best is None or phi >= self.best + self.rule.min_gain:
            self.best, self.since = phi, 0
        else:
            self.since += 1
        if self.rule.far > 0:
            dist = next((_scalar(info[k]) for k in self.DISTANCES if k in info), None)
            if dist is None:
                raise ValueError(f"StallStop.far needs the TCP's distance to the object in info ({' or '.join(self.DISTANCES)})")
            if dist <= self.rule.far:
                return False
        return self.since >= self.rule.patience

    def rate(self) -> float:
        return float(np.mean(self.unshaped)) if self.unshaped else 0.0


def policy_episode(env, policy, seed: int, sampled: bool, stall: Optional[StallStop] = None, potential=None,
                   max_steps: Optional[int] = None, shadow: bool = False, timings: Optional[dict] = None) -> dict:
    """One episode of the frozen SB3 ``policy`` in a policy env: greedy actions, or actions
    sampled from a torch stream seeded with ``seed`` (the same seed replays the same episode).

    Returns ``return``, ``success``, ``steps`` and, with a ``stall`` rule, ``stopped_at`` (the
    policy step it fired at, or None) and ``return_at_stop`` (the return up to then plus the
    rewards the ``max_steps`` − stop steps skipped would have had in the stall: the mean
    unshaped reward per step — time and force penalties — of the stalled stretch). ``shadow``: the rule only records
    where it would have stopped and the episode runs on (to measure the rule). ``timings``
    receives ``reset`` (s, the reset with what the keypoint provider does in it)."""
    if sampled:
        torch.manual_seed(seed)
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    if timings is not None:
        timings["reset"] = time.perf_counter() - t0
    watch = _StallWatch(stall, potential) if stall is not None else None
    done, steps, ret, success = False, 0, 0.0, False
    stopped_at, ret_at_stop = None, None
    while not done:
        action, _ = policy.predict(obs, deterministic=not sampled)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        ret += float(reward)
        success = success or bool(np.asarray(info.get("success", False)).item())
        done = bool(terminated or truncated)
        if watch is not None and stopped_at is None and not done and watch.stalled(info, float(reward)):
            stopped_at = steps
            ret_at_stop = ret + watch.rate() * max(0, (max_steps or steps) - steps)
            done = not shadow
    out = {"return": ret, "success": success, "steps": steps}
    if stall is not None:
        out.update(stopped_at=stopped_at, return_at_stop=ret_at_stop)
    return out


def flat_grad(params) -> torch.Tensor:
    """The parameters' ``.grad`` concatenated (zeros where a parameter has none)."""
    return torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params])


def set_flat_grad(params, flat: torch.Tensor) -> None:
    """Write a concatenated gradient back into the parameters' ``.grad``."""
    total = sum(p.numel() for p in params)
    if total != flat.numel():
        raise ValueError(f"gradient of {flat.numel()} values for parameters of {total}")
    i = 0
    for p in params:
        n = p.numel()
        p.grad = flat[i:i + n].reshape(p.shape).to(p.dtype).clone()
        i += n


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the reset seed, the seed of ψθ's cell draw, and where it runs."""

    seed: int
    sample_seed: int
    split: str = "train"
    variation: Optional[int] = None


@dataclass
class WorkerResult:
    episodes: list[dict] = field(default_factory=list)
    sum_rg: Optional[np.ndarray] = None  #: Σ R_n g_n (float32), with gradients
    sum_g: Optional[np.ndarray] = None  #: Σ g_n
    sum_rg_full: Optional[np.ndarray] = None  #: Σ R_full,n g_n with ``shadow_stall``: the returns of the episodes run to the end
    seconds: dict[str, float] = field(default_factory=dict)  #: reset / rebuild / psi / rollout / grad
    cpu_seconds: float = 0.0  #: the workers' CPU time for the run, summed (what other jobs on the cores do not inflate)


class RolloutWorker:
    """Runs episodes of the frozen ``policy`` (an SB3 zip path) with ψθ's keypoint (see the
    module docstring): training episodes in one kept env on the train split (its scene is
    rebuilt every few resets), held-out ones each in a fresh env. ``stall``: the rule that ends
    training episodes early (None: never); ``shadow_stall``: the rule only records where it
    would have stopped (``baselines/bench_reinforce.py --check-stall``). ``action_log``: an
    ``.npz`` path that receives the simulator-level actions of the training episodes when the
    worker closes (:class:`tac_maniskill.rl.envs.ActionLog`; ``bench_reinforce.py`` replays them)."""

    def __init__(self, env_id: str, policy: str, handle_family: Optional[str] = None, object_cells: bool = False,
                 sampled_actions: bool = False, stall: Optional[StallStop] = None, shadow_stall: bool = False,
                 num_keypoints: int = 1, action_log: Optional[str] = None, decoder_norm: bool = True, ik_retry: bool = False):
        from stable_baselines3 import PPO

        from tac_maniskill.reinforce.keypoint_net import KeypointNet
        from tac_maniskill.reinforce.learned_provider import LearnedKeypoints
        from tac_maniskill.tasks import task

        self.env_id, self.handle_family, self.action_log, self.ik_retry = env_id, handle_family, action_log, ik_retry
        self.sampled_actions, self.stall, self.shadow_stall = sampled_actions, stall, shadow_stall
        self.policy = PPO.load(policy, device="cpu")
        self.net = KeypointNet(num_keypoints=num_keypoints, decoder_norm=decoder_norm)
        self.provider = LearnedKeypoints(self.net, mode="sample", object_cells=object_cells)
        t = task(env_id)
        self.potential = POTENTIALS.get(t.task)
        self.max_steps = t.episode_policy_steps
        if stall is not None and self.potential is None:
            raise ValueError(f"stall stops need a shaping potential; {env_id} has none (allowed {sorted(POTENTIALS)})")
        self._train_env = None
        self._env("train", None)  # built once, up front (a first build costs seconds: renderer, assets)

    def _env(self, split: str, variation: Optional[int]):
        from tac_maniskill.rl.envs import make_policy_env

        def make(action_log=None):
            return make_policy_env(self.env_id, "tac_keypoints_axes", split=split, variation=variation, keypoints=self.provider,
                                   handle_family=self.handle_family, action_log=action_log, ik_retry=self.ik_retry)

        if split == "train" and variation is None:  # kept: it reuses its scene for several resets
            if self._train_env is None:
                self._train_env = make(self.action_log)
            return self._train_env, False
        return make(), True  # a held-out episode gets a fresh env, as evaluate_keypoints.py runs it

    def run(self, state_dict: dict, episodes: list[EpisodeSpec], mode: str = "sample", grad: bool = True) -> WorkerResult:
        from tac_maniskill.reinforce.reinforce import choice_spread, log_prob

        self.net.load_state_dict(state_dict)
        self.net.eval()
        self.provider.mode = mode
        self.provider.keep_graph = grad
        params = list(self.net.parameters())
        out = WorkerResult(seconds=dict(reset=0.0, rebuild=0.0, psi=0.0, rollout=0.0, grad=0.0, build=0.0))
        cpu0 = time.process_time()
        sum_rg = sum_g = sum_rg_full = None
        for spec in episodes:
            t0 = time.perf_counter()
            env, fresh = self._env(spec.split, spec.variation)
            out.seconds["build"] += time.perf_counter() - t0
            u = env.unwrapped
            rebuild = fresh or (u._reconfig_counter == 0 and u.reconfiguration_freq != 0)
            self.provider.generator = torch.Generator().manual_seed(spec.sample_seed)
            self.provider.seconds = 0.0
            t0, timings = time.perf_counter(), {}
            r = policy_episode(env, self.policy, spec.seed, self.sampled_actions,
                               stall=self.stall if spec.split == "train" else None, potential=self.potential,
                               max_steps=self.max_steps, shadow=self.shadow_stall, timings=timings)
            t_episode = time.perf_counter() - t0
            out.seconds["psi"] += self.provider.seconds  # rendering the camera and ψθ's forward pass, at reset
            out.seconds["rebuild" if rebuild else "reset"] += timings["reset"] - self.provider.seconds
            out.seconds["rollout"] += t_episode - timings["reset"]
            s = self.provider.last
            stopped = r.get("return_at_stop") is not None
            ret = r["return_at_stop"] if stopped else r["return"]  # with shadow_stall, what a stopped episode would have scored
            variation = spec.variation if spec.variation is not None else int(u.variation_idx[0])  # the kept env draws its own
            ep = {"seed": spec.seed, "variation": variation, "success": r["success"], "return": ret, "steps": r["steps"],
                  "cell": int(s.cells[0, 0]), "on_object": bool(s.on_object[0, 0]), "point": [round(float(x), 4) for x in s.points[0, 0]],
                  "rebuild": bool(rebuild)}
            if s.points_object is not None:
                ep["point_object"] = [round(float(x), 4) for x in s.points_object[0, 0]]
            if "stopped_at" in r:
                ep.update(stopped_at=r["stopped_at"], return_full=r["return"], return_at_stop=r["return_at_stop"])
            if grad:
                t0 = time.perf_counter()
                self.net.zero_grad(set_to_none=True)
                logp = log_prob(self.provider.last_logits, s.cells)[0]
                ep.update({k: float(v[0]) for k, v in choice_spread(self.provider.last_logits).items()})
                logp.backward()
                g = flat_grad(params)
                sum_rg = ret * g if sum_rg is None else sum_rg + ret * g
                sum_g = g.clone() if sum_g is None else sum_g + g
                if self.shadow_stall:
                    sum_rg_full = r["return"] * g if sum_rg_full is None else sum_rg_full + r["return"] * g
                ep["logp"] = float(logp.detach())
                self.provider.last_logits = None
                out.seconds["grad"] += time.perf_counter() - t0
            out.episodes.append(ep)
            if fresh:
                env.close()
        out.cpu_seconds = time.process_time() - cpu0
        if grad and sum_g is not None:
            out.sum_rg, out.sum_g = sum_rg.numpy(), sum_g.numpy()
            out.sum_rg_full = None if sum_rg_full is None else sum_rg_full.numpy()
        return out

    def close(self) -> None:
        if self._train_env is not None:
            self._train_env.close()
            self._train_env = None


def _worker_main(conn, kwargs: dict, threads: int) -> None:
    torch.set_num_threads(threads)
    import tac_maniskill  # noqa: F401  (registers the tasks in the new process)

    worker = RolloutWorker(**kwargs)
    conn.send("ready")
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                return
            try:
                reply = ("ok", worker.run(*msg))
            except Exception as e:  # the trainer re-raises it with the worker's traceback
                import traceback

                reply = ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
            conn.send(reply)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return  # the trainer is gone (killed): stop instead of running on as an orphan
    finally:
        worker.close()
        conn.close()


class RolloutPool:
    """``workers`` processes of :class:`RolloutWorker` (``workers=0``: one in this process).

    :meth:`run` splits a list of :class:`EpisodeSpec` into contiguous shares, one per worker,
    and returns the results in the list's order with the gradient sums added up."""

    def __init__(self, workers: int, threads: int = 1, **kwargs):
        """``kwargs``: :class:`RolloutWorker`'s arguments (with several workers, worker ``i``
        writes its ``action_log`` to ``<stem>_w<i>.npz``: :meth:`action_logs`)."""
        if workers < 0:
            raise ValueError(f"workers={workers}: allowed >= 0 (0: in this process)")
        if kwargs.get("stall") is not None and not isinstance(kwargs["stall"], StallStop):
            raise ValueError(f"stall={kwargs['stall']!r}: a StallStop or None")
        kwargs["policy"] = str(Path(kwargs["policy"]))
        self.workers = workers
        log = kwargs.get("action_log")
        if not log:
            self.action_logs: list[str] = []
        elif workers == 0:
            self.action_logs = [str(log)]
        else:
            self.action_logs = [str(Path(log).with_name(f"{Path(log).stem}_w{i}.npz")) for i in range(workers)]
        self._local = RolloutWorker(**kwargs) if workers == 0 else None
        self._procs, self._conns = [], []
        ctx = mp.get_context("spawn")
        for i in range(workers):
            parent, child = ctx.Pipe()
            wkw = {**kwargs, "action_log": self.action_logs[i]} if log else kwargs
            p = ctx.Process(target=_worker_main, args=(child, wkw, threads), daemon=True)
            p.start()
            self._procs.append(p)
            self._conns.append(parent)
        for c in self._conns:
            if c.recv() != "ready":
                raise RuntimeError("a rollout worker failed to start")

    def run(self, net: torch.nn.Module, episodes: list[EpisodeSpec], mode: str = "sample", grad: bool = True) -> WorkerResult:
        state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        if self._local is not None:
            return self._local.run(state, episodes, mode, grad)
        shares = np.array_split(np.arange(len(episodes)), len(self._conns))
        busy = []
        for conn, idx in zip(self._conns, shares):
            if len(idx):
                conn.send((state, [episodes[i] for i in idx], mode, grad))
                busy.append(conn)
        total = WorkerResult(seconds={})
        for conn in busy:
            status, res = conn.recv()
            if status != "ok":
                raise RuntimeError(f"rollout worker failed: {res}")
            total.episodes += res.episodes
            total.cpu_seconds += res.cpu_seconds
            for k, v in res.seconds.items():
                total.seconds[k] = total.seconds.get(k, 0.0) + v
            for name in ("sum_rg", "sum_g", "sum_rg_full"):
                mine, theirs = getattr(total, name), getattr(res, name)
                if theirs is not None:
                    setattr(total, name, theirs if mine is None else mine + theirs)
        return total

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
        for conn in self._conns:
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
        self._procs, self._conns = [], []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

