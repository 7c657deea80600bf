"""Train a task policy with stable-baselines3 PPO (the paper's Table III hyperparameters).

    python baselines/train_ppo.py --env-id TAC-DoorOpen-v1 --method tac_keypoints_axes --seed 0
    python baselines/train_ppo.py --env-id TAC-DoorOpen-v1 --help      # the door's defaults

Methods: ``ee_space`` (continuous pd_ee_delta_pose), ``tac_manual``, ``tac_keypoints``,
``tac_keypoints_axes`` (see :mod:`tac_maniskill.rl.envs`). The defaults are the presets of the
task ``--env-id`` names (:mod:`tac_maniskill.tasks`: budget, priority levels, Table III's
entropy bonus and learning rate). Trains on the train split with ``--num-envs`` CPU envs (one
per subprocess) or, with ``--sim-backend physx_cuda`` on a CUDA machine, one batched ManiSkill
env of ``--num-envs`` GPU-simulated scenes (``rl.envs.make_batched_vec_env``; built and tested
on the CPU simulator with one env, not yet run on a GPU); writes to
``<run-dir>/<env id>/<exp name>/seed<k>/`` (``--exp-name``, a free name, by default the method):

The PPO update is the paper's whatever the number of env processes: n_steps x 20 samples
(2400; door 4800) in minibatches of 80 (door 120), 4 epochs (``--rollout-envs``). Rewards are
divided by a running estimate of the discounted return's std and observations standardised
inside the policy (``--reward-norm``, ``--obs-norm``), so that the value loss does not swamp
SB3's global gradient clip (``diag/clip_scale`` in TensorBoard; measured in
``docs/experiments.md``).

- ``config.json`` (the arguments with the run's ``exp_name``, the resolved budget and evaluation
  interval, and ``update``: the effective samples, minibatch size and gradient steps of one PPO
  update; ``report.py`` groups runs by it), ``state.json`` (progress, eval history, wall time
  by phase, finished flag);
- ``checkpoints/latest.zip`` every ``--checkpoint-every`` policy steps (``--resume`` continues
  from it, losing at most one interval), ``final.zip`` at the end;
- ``eval.json``: success on the held-out test variations every ``--eval-every`` policy steps,
  with the last 100 training episodes' mean return, success and best progress measures at that
  point (``train_return``, ``train_success``, ``train_best``: the training curve that says
  whether a run is still learning);
- TensorBoard logs under ``tb/`` (PPO losses, ``train/approx_kl``, ``train/entropy_loss``,
  ``rollout/success``, ``eval/success_rate`` vs env steps, and ``diag/``: the policy, value and
  entropy gradient norms and the clip's scale, :mod:`tac_maniskill.rl.ppo_diagnostics`).

A run directory that holds a run is not overwritten without ``--resume`` or ``--force``;
``--resume`` refuses settings other than those in the run's ``config.json``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from tqdm import tqdm

from tac_maniskill.cli import EnvId, Method, check_choices, task_cli
from tac_maniskill.rl.envs import (HOLD_STEPS, METHODS, check_env_id, check_handle_families, check_keypoints, check_method,
                                  check_variation_indices, env_factory)
from tac_maniskill.rl.evaluation import EvalEnvs, evaluate_policy
from tac_maniskill.rl.checkpoints import load_policy_weights
from tac_maniskill.rl.episode_measures import EpisodeBest, RecentEpisodes
from tac_maniskill.rl.presets import PAPER_PPO, PAPER_ROLLOUT_ENVS, ppo_update_sizes
from tac_maniskill.rl.obs_norm import RunningObsNorm, obs_normalizers
from tac_maniskill.rl.ppo_diagnostics import UpdateDiagnostics
from tac_maniskill.rl.runs import (RUN_IN_USE_EXIT, RunInUse, check_exp_name, lock_run, prepare_run_dir, read_run_state,
                                   rebuild_run_state, write_json)
from tac_maniskill.tasks import ENV_IDS, REGISTRY, task

REWARD_NORM_FILE = "reward_norm.pkl"

#: Policy-step budget per task shared by all methods (the registry's ``budget``).
DEFAULT_BUDGET = {env_id: t.budget for env_id, t in REGISTRY.items()}
#: Held-out evaluations per run when --eval-every is not given (every budget / this many steps,
#: but no more often than every DEFAULT_MIN_EVAL_EVERY: an evaluation is 30 episodes, up to
#: 3600 policy steps (door 7200), which would otherwise be a fifth of a 100k button run).
DEFAULT_EVALS_PER_RUN = 10
DEFAULT_MIN_EVAL_EVERY = 25_000
#: Settings of a run that --resume must not change (a run folder holds one configuration).
RESUME_FIXED = ("method", "rollout_envs", "minibatch_size", "reward_norm", "obs_norm", "ent_coef", "learning_rate", "keypoints",
                "priority_levels", "handle_families", "train_variations", "handle_reward_radius")
#: Fields whose default is the task's preset: left out (None) when an Args is made, they are
#: filled in from the registry (a config.json written before that holds None for them, too).
TASK_PRESET_FIELDS = ("total_steps", "priority_levels", "ent_coef", "learning_rate")


@dataclass
class Args:
    """Train (or resume) one PPO run; the defaults are the presets of the task --env-id names."""

    env_id: EnvId = ENV_IDS[0]
    method: Method = "tac_keypoints_axes"
    exp_name: Optional[str] = None
    """the run's name, its folder under <run-dir>/<env id>/ (unset: the method)"""
    seed: int = 0
    total_steps: int = None  # type: ignore[assignment]  # the task's preset (TASK_PRESET_FIELDS)
    """policy steps of the run, all envs together (preset: the task's budget)"""
    num_envs: int = 4
    sim_backend: Literal["physx_cpu", "physx_cuda"] = "physx_cpu"
    """physx_cpu: --num-envs env processes; physx_cuda: one batched GPU env of --num-envs scenes"""
    run_dir: Path = Path("runs")
    checkpoint_every: int = 5_000
    eval_every: Optional[int] = None
    """policy steps between held-out evaluations (unset: total steps / 10, at least 25k)"""
    eval_variations: int = 15
    eval_sampled: bool = True
    """also evaluate with actions sampled from the policy, not only its most likely ones"""
    keypoints: str = "descriptor"
    """keypoint provider: descriptor, ground_truth, ground_truth:<name>[,<name>...] or jittered:<name>"""
    eval_keypoints: Optional[str] = None
    """keypoint provider of the held-out evaluations (unset: --keypoints)"""
    handle_families: tuple[str, ...] = ()
    """door: env process i trains on handle family i mod n, evaluations run on each (unset: the default family)"""
    train_variations: tuple[int, ...] = ()
    """training-split indices the training envs draw from (unset: all); an index given k times is drawn k times as often"""
    handle_reward_radius: Optional[float] = None
    """door: pay the handle term's turns down only with the TCP this close to the lever's middle, m (unset: the paper's reward)"""
    priority_levels: int = None  # type: ignore[assignment]
    """TAC methods: controllers composed per step (preset: the task's)"""
    ent_coef: float = None  # type: ignore[assignment]
    """entropy bonus (preset: the task's Table III value)"""
    learning_rate: float = None  # type: ignore[assignment]
    """Adam step size (preset: the task's Table III value)"""
    rollout_envs: int = PAPER_ROLLOUT_ENVS
    """samples per PPO update = n_steps x this, however many processes collect them; 0: n_steps per process"""
    minibatch_size: Optional[int] = None
    """samples per PPO minibatch (unset: the update's samples / the task's n_minibatches)"""
    reward_norm: bool = True
    """divide rewards by a running estimate of the discounted return's std (checkpointed)"""
    obs_norm: Literal["running", "none"] = "running"
    """observation scaling inside the policy: running mean/std per feature, or none (raw)"""
    resume: bool = False
    force: bool = False
    device: str = "cpu"
    torch_threads: int = 1
    """intra-op threads of the learner process"""
    record_actions: Optional[Path] = None
    """write the pd_ee_delta_pose actions sent to the simulator to this .npz (one CPU env process)"""
    init_from: Optional[Path] = None
    """start from this SB3 .zip's policy and value weights (e.g. a behaviour clone); needs --obs-norm none"""
    demos: Optional[Path] = None
    """a .demos.npz of the scripted plan: behaviour cloning on it after every PPO update (TAC methods)"""
    demo_coef: float = 1.0
    """weight of the demonstrations' negative log-likelihood (with --demos)"""
    demo_decay: float = 1.0
    """per-update factor on --demo-coef, in (0, 1] (1: a constant weight)"""
    tag: Optional[str] = None
    """deprecated, use --exp-name: names the run <method>+<tag>"""

    def __post_init__(self):
        check_env_id(self.env_id)
        t = task(self.env_id)
        preset = dict(total_steps=t.budget, priority_levels=t.priority_levels, ent_coef=t.ppo.ent_coef, learning_rate=t.ppo.learning_rate)
        for key, value in preset.items():
            if getattr(self, key) is None:
                setattr(self, key, value)

    @classmethod
    def for_task(cls, env_id: str = ENV_IDS[0], **kw) -> "Args":
        """The arguments of a run on ``env_id`` with that task's presets (budget, priority
        levels, entropy bonus, learning rate), ``kw`` overriding any field."""
        return cls(env_id=env_id, **kw)

    @classmethod
    def from_config(cls, config: dict) -> "Args":
        """The arguments a run's ``config.json`` records: keys it lacks (written before they
        existed) take today's defaults, None for a task-preset field means that preset, keys
        that are no fields (``update``, ``normalize``, ...) are ignored."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kw = {key: Path(value) if value is not None and "Path" in str(fields[key].type) else value
              for key, value in config.items() if key in fields}
        kw = {key: tuple(value) if isinstance(value, list) else value for key, value in kw.items()}  # JSON stores tuples as lists
        return cls(**kw)


def cli(argv: list[str] | None = None) -> Args:
    """The command line's arguments, with the defaults of the task its --env-id names."""
    return task_cli(Args, Args.for_task, argv, description="Train (or resume) one PPO run of a task policy.")


def exp_name(args: Args) -> str:
    """The run's name: --exp-name, else the method (``<method>+<tag>`` with the deprecated --tag)."""
    if args.exp_name is not None:
        return args.exp_name
    return args.method if args.tag is None else f"{args.method}+{args.tag}"


def run_path(args: Args) -> Path:
    return args.run_dir / args.env_id / exp_name(args) / f"seed{args.seed}"


def update_sizes(args: Args) -> dict[str, int]:
    """Steps per env process, samples and minibatch size of one PPO update of this run."""
    hp = PAPER_PPO[args.env_id]
    return ppo_update_sizes(hp.n_steps, hp.n_minibatches, args.num_envs, args.rollout_envs, args.minibatch_size)


def eval_every(args: Args, total: int) -> int:
    return args.eval_every if args.eval_every is not None else default_eval_every(total)


def default_eval_every(total: int) -> int:
    return max(DEFAULT_MIN_EVAL_EVERY, total // DEFAULT_EVALS_PER_RUN)


def _validate(args: Args) -> int:
    check_env_id(args.env_id)
    check_method(args.method)
    check_choices(args)
    total = args.total_steps
    if total <= 0:
        raise ValueError(f"total_steps={total} must be positive")
    if args.exp_name is not None and args.tag is not None:
        raise ValueError(f"--exp-name {args.exp_name!r} and --tag {args.tag!r}: give one (--tag is the deprecated spelling)")
    name = check_exp_name(exp_name(args))
    if args.tag is not None:
        import warnings

        warnings.warn(f"--tag is deprecated: pass --exp-name {name}", FutureWarning, stacklevel=2)
    if name in METHODS and name != args.method:
        raise ValueError(f"--exp-name {name!r} is the default name of method {name}'s runs; pick another name for a {args.method} run")
    check_keypoints(args.keypoints)
    if args.eval_keypoints is not None:
        check_keypoints(args.eval_keypoints, "eval_keypoints")
    check_handle_families(args.env_id, args.handle_families)
    if args.handle_families and (args.sim_backend != "physx_cpu" or args.num_envs % len(args.handle_families)):
        raise ValueError(f"--handle-families {list(args.handle_families)}: needs CPU env processes, --num-envs a multiple of "
                         f"{len(args.handle_families)} (one process per family or more), not {args.num_envs} on {args.sim_backend}")
    check_variation_indices(args.env_id, "train", args.handle_families, args.train_variations, "--train-variations")
    if args.handle_reward_radius is not None and (args.env_id != "TAC-DoorOpen-v1" or not args.handle_reward_radius > 0):
        raise ValueError(f"--handle-reward-radius {args.handle_reward_radius}: allowed for TAC-DoorOpen-v1 only, a distance "
                         f"in metres > 0 (this run: {args.env_id})")
    if args.priority_levels < 1:
        raise ValueError(f"priority_levels={args.priority_levels} must be >= 1")
    if args.num_envs < 1:
        raise ValueError(f"num_envs={args.num_envs} must be >= 1")
    if args.sim_backend == "physx_cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError("--sim-backend physx_cuda needs a CUDA GPU, and torch sees none here; use physx_cpu (env processes)")
    if args.torch_threads < 1:
        raise ValueError(f"torch_threads={args.torch_threads} must be >= 1")
    if args.learning_rate <= 0:
        raise ValueError(f"learning_rate={args.learning_rate} must be positive")
    if args.ent_coef < 0:
        raise ValueError(f"ent_coef={args.ent_coef} must be >= 0")
    if args.rollout_envs < 0:
        raise ValueError(f"rollout_envs={args.rollout_envs}: allowed 0 (n_steps per process) or >= 1 (the paper: 20)")
    if args.minibatch_size is not None:
        batch = update_sizes(args)["samples"]
        if not 1 < args.minibatch_size <= batch or batch % args.minibatch_size:
            raise ValueError(f"minibatch_size={args.minibatch_size}: allowed a divisor > 1 of the update's {batch} samples "
                             f"(n_steps x num_envs)")
    if args.checkpoint_every <= 0 or (args.eval_every is not None and args.eval_every <= 0):
        raise ValueError(f"checkpoint_every={args.checkpoint_every} and eval_every={args.eval_every} must be positive")
    if args.record_actions is not None and (args.num_envs != 1 or args.sim_backend != "physx_cpu"):
        raise ValueError(f"--record-actions needs one CPU env process, not num_envs={args.num_envs} on {args.sim_backend}")
    if args.init_from is not None and not args.init_from.is_file():
        raise FileNotFoundError(f"--init-from {args.init_from}: no such file (an SB3 .zip)")
    if args.demos is not None:
        if args.method == "ee_space":
            raise ValueError("--demos: the demonstrations are TAC controller choices; ee_space has continuous actions")
        if not args.demos.is_file():
            raise FileNotFoundError(f"--demos {args.demos}: no such file (a .demos.npz from baselines/pretrain_bc.py)")
        if args.obs_norm != "none":
            raise ValueError(f"--demos with --obs-norm {args.obs_norm}: the demonstrations' observations are raw; pass --obs-norm none")
        from tac_maniskill.rl.ppo_with_demos import check_demo_schedule

        check_demo_schedule(args.demo_coef, args.demo_decay)
    if args.init_from is not None and args.obs_norm != "none":
        raise ValueError(f"--init-from with --obs-norm {args.obs_norm}: the initial policy has no observation statistics; pass --obs-norm none")
    return total


def _callbacks(args, out: Path, state: dict, total: int, eval_envs: EvalEnvs, recent: RecentEpisodes):
    from stable_baselines3.common.callbacks import BaseCallback

    every = eval_every(args, total)
    diagnostics = UpdateDiagnostics()

    class Progress(BaseCallback):
        """tqdm bar, periodic checkpoints (with state.json), held-out evaluation, gradient
        diagnostics per update (``diag/`` in TensorBoard), the best progress measures of each
        training episode (``rollout/best_<measure>``, e.g. the closest the hand came to the door
        handle and the furthest it turned it), the observation statistics with
        ``--obs-norm running``, and wall time by phase (``state.json`` ``timing``)."""

        def _on_training_start(self):
            self.pending: list[np.ndarray] = []  # raw observations of the current rollout
            self.best = EpisodeBest(task(args.env_id).progress_measures, self.training_env.num_envs)
            self.bar = tqdm(total=total, initial=self.num_timesteps, desc=f"{args.env_id} {args.method} s{args.seed}", unit="step")
            self.next_ckpt = (self.num_timesteps // args.checkpoint_every + 1) * args.checkpoint_every
            self.next_eval = (self.num_timesteps // every + 1) * every
            self.timing = state.setdefault("timing", {"rollout_s": 0.0, "update_s": 0.0, "eval_s": 0.0, "checkpoint_s": 0.0})
            self.mark, self.mark_cpu = time.perf_counter(), time.process_time()
            if args.init_from is not None and not state["evals"]:  # the starting point of the curve
                self._timed("eval_s", run_eval, self.model, args, out, state, self.logger, eval_envs, recent)

        # wall time and this process's CPU time by phase (``<phase>_s`` / ``<phase>_cpu_s``): the
        # CPU time does not count what other processes on the cores took
        def _timed(self, key, fn, *a):
            t, c = time.perf_counter(), time.process_time()
            res = fn(*a)
            dt, dc = time.perf_counter() - t, time.process_time() - c
            self._add(key, dt, dc)
            self.excluded, self.excluded_cpu = self.excluded + dt, self.excluded_cpu + dc
            return res

        def _lap(self, key):
            now, cpu = time.perf_counter(), time.process_time()
            self._add(key, now - self.mark - self.excluded, cpu - self.mark_cpu - self.excluded_cpu)
            self.mark, self.mark_cpu, self.excluded, self.excluded_cpu = now, cpu, 0.0, 0.0

        def _add(self, key, wall, cpu):
            self.timing[key] = self.timing.get(key, 0.0) + wall
            cpu_key = key.replace("_s", "_cpu_s")
            self.timing[cpu_key] = self.timing.get(cpu_key, 0.0) + cpu

        excluded = excluded_cpu = 0.0

        def _on_rollout_start(self):
            self._lap("update_s")
            # the observations of the last rollout enter the statistics only after the PPO
            # update on that rollout, so each update sees the normalisation its data was
            # collected with
            if self.pending:
                for norm in obs_normalizers(self.model.policy):
                    norm.update(np.concatenate(self.pending))
                self.pending = []

        def _on_rollout_end(self):
            self._lap("rollout_s")
            diag = diagnostics(self.model, self.logger)
            self.bar.set_postfix(clip_scale=f"{diag.get('clip_scale', 1.0):.2f}", refresh=False)

        def _on_step(self):
            if args.obs_norm == "running":
                self.pending.append(np.array(self.locals["new_obs"], dtype=np.float32))
            self.bar.update(self.training_env.num_envs)
            infos = self.locals.get("infos", [])
            for info in infos:
                ep = info.get("episode")
                if ep is not None:
                    self.logger.record_mean("rollout/success", float(info.get("success", False)))
                    recent.add_episode(ep["r"], info.get("success", False))
            for ended in self.best.update(infos, self.locals.get("dones", [False] * len(infos))):
                recent.add_best(ended)
                for key, value in ended.items():
                    self.logger.record_mean(f"rollout/{key}", value)
            if self.num_timesteps >= self.next_ckpt:
                self.next_ckpt += args.checkpoint_every
                self._timed("checkpoint_s", save_checkpoint, self.model, out, state)
            if self.num_timesteps >= self.next_eval:
                self.next_eval += every
                self._timed("eval_s", run_eval, self.model, args, out, state, self.logger, eval_envs, recent)
            return True

        def _on_training_end(self):
            self._lap("update_s")
            self.bar.close()

    return Progress()


def save_checkpoint(model, out: Path, state: dict) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    ckpt = out / "checkpoints"
    ckpt.mkdir(parents=True, exist_ok=True)
    env = model.get_env()
    if isinstance(env, VecNormalize):  # the reward scale's statistics (the observation ones are in the .zip)
        tmp = ckpt / "reward_norm.tmp.pkl"
        env.save(tmp)
        tmp.replace(ckpt / REWARD_NORM_FILE)
    tmp = ckpt / "latest.tmp.zip"
    model.save(tmp)
    tmp.replace(ckpt / "latest.zip")  # atomic: a kill mid-save keeps the previous checkpoint
    state["timesteps"] = int(model.num_timesteps)
    write_json(out / "state.json", state)


def run_eval(model, args: Args, out: Path, state: dict, logger, envs: EvalEnvs | None = None,
             recent: RecentEpisodes | None = None) -> dict:
    """Held-out success with the policy's most likely actions (``success_rate``) and, with
    ``--eval-sampled``, with actions sampled from it (``success_rate_sampled``; seeded), beside
    ``recent``'s training episodes (:meth:`RecentEpisodes.summary`: ``train_return``,
    ``train_success``, ``train_best``, over the last ``train_episodes`` ≤ 100; none before the
    first episode, or after a resume until one ends). With
    ``--handle-families`` each family's held-out doors are run: the rates are the mean over the
    families, ``per_family`` holds each."""
    import torch

    kw = dict(keypoints=args.eval_keypoints or args.keypoints, seed=args.seed, priority_levels=args.priority_levels, envs=envs)
    families = args.handle_families or (None,)
    t, c = time.perf_counter(), time.process_time()
    modes = {"success_rate": True, "success_rate_sampled": False} if args.eval_sampled else {"success_rate": True}
    rates: dict[str, dict] = {key: {} for key in modes}
    results = {}
    for key, deterministic in modes.items():
        rng = torch.get_rng_state()
        if not deterministic:
            torch.manual_seed(args.seed + int(model.num_timesteps))
        for family in families:
            res = evaluate_policy(model, args.env_id, args.method, range(args.eval_variations), deterministic=deterministic,
                                  handle_family=family, **kw)
            rates[key][family] = res["success_rate"]
            results.setdefault(family, res)
        torch.set_rng_state(rng)  # training's own sampling stream is left as it was
    entry = {"env_steps": int(model.num_timesteps)}
    for key, per in rates.items():
        entry[key] = float(np.mean(list(per.values())))
        logger.record(f"eval/{key}", entry[key])
        if args.handle_families:
            for family, rate in per.items():
                logger.record(f"eval/{key}/{family}", rate)
    if args.handle_families:
        entry["per_family"] = {f: {key: rates[key][f] for key in rates} for f in families}
    entry.update(recent.summary() if recent is not None else {})
    entry["eval_s"], entry["eval_cpu_s"] = round(time.perf_counter() - t, 2), round(time.process_time() - c, 2)
    entry["wall_s"] = round(time.time() - state["start_time"], 1)
    state.setdefault("evals", []).append(entry)
    logger.dump(model.num_timesteps)
    write_json(out / "eval.json", state["evals"])
    write_json(out / "state.json", state)
    return results[families[0]]


def make_model(args: Args, venv, algo=None, tensorboard_log: str | None = None):
    """The PPO model of a new run over ``venv``: Table III's settings, the update sizes of
    :func:`update_sizes` (by default the paper's 2400 samples a update in minibatches of 80,
    door 4800 / 120, however many env processes) and ``--obs-norm``'s features extractor."""
    from stable_baselines3 import PPO

    algo = algo or PPO
    hp = PAPER_PPO[args.env_id]
    sizes = update_sizes(args)
    policy_kwargs = dict(features_extractor_class=RunningObsNorm) if args.obs_norm == "running" else None
    return algo(
        "MlpPolicy", venv, policy_kwargs=policy_kwargs, n_steps=sizes["n_steps_per_env"], batch_size=sizes["minibatch"], n_epochs=hp.n_epochs,
        gamma=hp.gamma, gae_lambda=hp.gae_lambda, clip_range=hp.clip_range, ent_coef=args.ent_coef,
        vf_coef=hp.vf_coef, max_grad_norm=hp.max_grad_norm, learning_rate=args.learning_rate,
        seed=args.seed, tensorboard_log=tensorboard_log, device=args.device, verbose=0,
    )


def _check_resume_config(args: Args, out: Path, venv) -> None:
    """--resume continues the configuration the run folder holds; a changed setting is refused
    (settings a run from before they existed did not record are not checked; None for a task
    preset, as configs written before the presets were resolved hold, is that preset)."""
    path = out / "config.json"
    if not path.exists():
        return
    saved = json.loads(path.read_text())
    theirs = Args.from_config(saved)
    for key in RESUME_FIXED:
        mine = getattr(args, key)
        if key in saved and getattr(theirs, key) != mine:
            venv.close()
            raise ValueError(f"--resume of {out}: it was run with {key}={saved[key]!r}, not {mine!r}; "
                             f"pass the same value, or give the new setting its own --exp-name or --run-dir")


def main(args: Args) -> Path:
    """Train (or resume) one run; returns its directory."""
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(args.torch_threads)
    try:
        return _train(args)
    finally:
        torch.set_num_threads(prev)


def _train(args: Args) -> Path:
    total = _validate(args)
    lock = lock_run(run_path(args))  # held to the end of the run: one process trains a run folder
    try:
        return _train_locked(args, total)
    finally:
        lock.close()


def _train_locked(args: Args, total: int) -> Path:
    out = prepare_run_dir(run_path(args), args.resume, args.force)
    state_path = out / "state.json"
    if args.resume and (state_path.exists() or (out / "final.json").exists()):
        # before any env is built; also a finished run restored without its policy (run_archive.py restore's
        # marker) and one whose state.json was deleted after it was found corrupt (rebuilt from final.json)
        done = read_run_state(out) if state_path.exists() else rebuild_run_state(out)
        if done.get("finished"):
            print(f"{out} is already finished ({done['timesteps']} steps)")
            return out

    from stable_baselines3.common.utils import configure_logger
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    if args.demos is not None:
        from tac_maniskill.rl.ppo_with_demos import PPOWithDemos as PPO
    else:
        from stable_baselines3 import PPO

    hp = PAPER_PPO[args.env_id]
    env_kwargs = dict(env_id=args.env_id, method=args.method, split="train", keypoints=args.keypoints, hold_steps=HOLD_STEPS,
                      priority_levels=args.priority_levels)
    if args.handle_reward_radius is not None:
        env_kwargs["handle_reward_radius"] = args.handle_reward_radius
    if args.record_actions is not None:
        env_kwargs["action_log"] = str(args.record_actions)
    if args.train_variations:
        env_kwargs["variation_pool"] = tuple(args.train_variations)
    if args.sim_backend == "physx_cuda":
        from tac_maniskill.rl.envs import make_batched_vec_env

        venv = make_batched_vec_env(num_envs=args.num_envs, sim_backend=args.sim_backend, **env_kwargs)
    else:
        families = args.handle_families or (None,)
        fns = [env_factory(**env_kwargs, handle_family=families[i % len(families)]) for i in range(args.num_envs)]
        venv = SubprocVecEnv(fns, start_method="forkserver") if args.num_envs > 1 else DummyVecEnv(fns)
    venv.seed(args.seed)
    demos = None
    if args.demos is not None:  # checked before the run writes its state
        from tac_maniskill.rl.ppo_with_demos import load_demonstrations

        try:
            demos = load_demonstrations(args.demos, venv.observation_space, venv.action_space)
        except ValueError:
            venv.close()
            raise
    sizes = update_sizes(args)
    ckpt = out / "checkpoints" / "latest.zip"
    if args.resume and ckpt.exists():
        state = read_run_state(out) if state_path.exists() else rebuild_run_state(out)
        _check_resume_config(args, out, venv)
        if args.reward_norm:
            saved = ckpt.parent / REWARD_NORM_FILE
            venv = VecNormalize.load(str(saved), venv) if saved.exists() else VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=hp.gamma)
        model = PPO.load(ckpt, env=venv, device=args.device, tensorboard_log=str(out / "tb"))
        print(f"resuming {out} at {model.num_timesteps} steps")
    else:
        config = {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(args).items()}
        config["exp_name"], config["total_steps"], config["eval_every"] = exp_name(args), total, eval_every(args, total)
        config["update"] = {**sizes, "epochs": hp.n_epochs, "gradient_steps": hp.n_epochs * -(-sizes["samples"] // sizes["minibatch"])}
        state = {"config": config, "timesteps": 0, "evals": [], "finished": False, "start_time": time.time()}
        write_json(out / "config.json", state["config"])
        if args.reward_norm:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=hp.gamma)
        model = make_model(args, venv, PPO, tensorboard_log=str(out / "tb"))
        if args.init_from is not None:
            load_policy_weights(model, args.init_from)
        write_json(state_path, state)
    if demos is not None:
        model.attach_demonstrations(*demos, args.demo_coef, args.demo_decay)
    state.setdefault("start_time", time.time())
    eval_envs, recent = EvalEnvs(), RecentEpisodes()
    remaining = total - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=_callbacks(args, out, state, total, eval_envs, recent), reset_num_timesteps=False, tb_log_name="ppo")
    else:  # cut off in its final evaluation: no learn() sets the logger up, so set it up for that evaluation
        model.set_logger(configure_logger(model.verbose, model.tensorboard_log, "ppo", reset_num_timesteps=False))
    save_checkpoint(model, out, state)
    model.save(out / "final.zip")
    if not state["evals"] or state["evals"][-1]["env_steps"] != model.num_timesteps:
        run_eval(model, args, out, state, model.logger, eval_envs, recent)
        timing, entry = state.setdefault("timing", {}), state["evals"][-1]
        for key in ("eval_s", "eval_cpu_s"):
            timing[key] = timing.get(key, 0.0) + entry[key]
    eval_envs.close()
    state["finished"] = True
    state["env_id"], state["method"], state["seed"], state["exp_name"] = args.env_id, args.method, args.seed, exp_name(args)
    write_json(state_path, state)
    write_json(out / "final.json", {"env_id": args.env_id, "method": args.method, "seed": args.seed, "keypoints": args.keypoints,
                                    "priority_levels": args.priority_levels, "reward_norm": args.reward_norm, "obs_norm": args.obs_norm,
                                    "minibatch_size": args.minibatch_size, "demos": None if args.demos is None else str(args.demos),
                                    "demo_coef": args.demo_coef if args.demos is not None else None,
                                    "demo_decay": args.demo_decay if args.demos is not None else None, "exp_name": exp_name(args),
                                    "env_steps": int(model.num_timesteps)})
    venv.close()
    print(f"done: {out} success {state['evals'][-1]['success_rate']:.2f} at {model.num_timesteps} steps")
    return out


if __name__ == "__main__":
    try:
        main(cli())
    except RunInUse as e:  # a distinct status, so that a grid lane can go on to its next run
        print(f"train_ppo: {e}", file=sys.stderr)
        sys.exit(RUN_IN_USE_EXIT)
