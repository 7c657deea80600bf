"""Gather training runs into the results table, a JSON summary and learning curves.

    python baselines/report.py --run-dir runs runs/from_bc --out results/ppo

Reads every finished ``train_ppo.py`` run ``<run-dir>/<env id>/<exp name>/seed<k>/``: its
``config.json`` (the method and settings) and ``eval.json`` (held-out success vs env steps; the
final success of a run is its last evaluation). Runs are grouped by env id and exp name (the
config's ``exp_name``, or the run's folder for a config written before the key); the seeds of a
group must agree on the settings in :data:`GROUP_SETTINGS`. Writes ``<out>/table.md`` (mean
(std) over seeds beside the paper's Table I: the rows named by a method are train_ppo's
defaults, the others are variants, and runs started from another model's weights,
``train_ppo --init-from``, have a table of their own), ``<out>/headline.md`` (the README's
table), ``<out>/summary.json`` (``{env id: {exp name: {mean, std, seeds, env_steps,
steps_to_<t>, sampled, method, settings}}}``, ``settings``: those that differ from
train_ppo's defaults) and ``<out>/curves_<env id>.png`` (success vs env steps, mean ± std over
seeds, every group) and ``<out>/in_progress.md`` (each unfinished run: its steps so far of its
budget and its latest held-out evaluation, so a grid can be watched while it runs; its runs are
in no other table until they finish). Each finished run's config and history is copied to
``<out>/runs/<env id>/<exp name>/seed<k>.json``, with its trained policy beside it
(``seed<k>.final.zip``, the run's ``final.zip``, a few hundred kB, and its config as
``seed<k>.final.json``: a clean clone can evaluate it without the run folder), and the copies already there are reported too
(``--no-keep-committed`` reports only what is under ``--run-dir``).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tyro

import train_ppo
from tac_maniskill.rl.runs import committed_run_records, scalar_at, tensorboard_scalars
from tac_maniskill.rl.envs import DEFAULT_KEYPOINTS, KEYPOINT_METHODS, METHODS
from tac_maniskill.tasks import ENV_IDS, REGISTRY

#: Paper Table I: success on 15 held-out variations, mean (std) over 5 seeds (the registry's ``paper``).
PAPER = {env_id: dict(t.paper) for env_id, t in REGISTRY.items()}
#: The settings a group of runs is one configuration of (``init_from`` and ``demos``: whether
#: the run had them; their files differ by seed).
GROUP_SETTINGS = ("method", "keypoints", "priority_levels", "rollout_envs", "minibatch_size", "reward_norm", "obs_norm", "ent_coef",
                  "learning_rate", "handle_reward_radius", "init_from", "demos", "demo_coef", "demo_decay")
#: Settings a PPO run from a clone may change and still be a "from a scripted-plan clone" cell
#: of its method in the headline table.
CLONE_SETTINGS = {"init_from", "demos", "demo_coef", "demo_decay", "ent_coef", "learning_rate", "rollout_envs", "obs_norm", "reward_norm"}
#: What the earlier per-process update changed against today's defaults.
PER_PROCESS_SETTINGS = {"rollout_envs", "obs_norm", "reward_norm"}
CONVERTER = "scripts/convert_results_to_exp_names.py"


@dataclass
class Args:
    """Gather finished train_ppo runs into results tables, a JSON summary and learning curves."""

    run_dir: list[Path] = field(default_factory=lambda: [Path("runs")])
    """folders of train_ppo runs (<dir>/<env id>/<exp name>/seed<k>/); several may be given"""
    out: Path = Path("results")
    sampled_dir: Path | None = Path("results/ppo/sampled")
    """<env id>/<exp name>/seed<k>.json of evaluate.py --no-deterministic, for runs evaluated before --eval-sampled"""
    clone_dir: Path | None = Path("results/ppo/clones")
    """JSONs of pretrain_bc.py (behaviour clones, no PPO): their own table, <out>/clones.json"""
    random_dir: Path | None = Path("results/ppo/random")
    """<env id>/<method>.json of evaluate_random.py: random_<method> rows and flat lines"""
    threshold: float = 0.8
    """sample efficiency: the policy steps at which a group's mean held-out success first reaches this"""
    keep_committed: bool = True
    """also report the copies in <out>/runs/ (runs whose folders are gone); a run under --run-dir replaces its copy"""


@dataclass
class Group:
    """The finished runs of one experiment (an env id and exp name): one configuration."""

    settings: dict
    seeds: list = field(default_factory=list)  #: each seed's evaluation history
    names: list = field(default_factory=list)  #: where each came from (for error messages)


def run_settings(config: dict) -> dict:
    """The :data:`GROUP_SETTINGS` of a run's config (keys it lacks take train_ppo's defaults)."""
    args = train_ppo.Args.from_config(config)
    settings = {k: getattr(args, k) for k in GROUP_SETTINGS}
    settings["init_from"], settings["demos"] = args.init_from is not None, args.demos is not None
    if args.method not in KEYPOINT_METHODS:  # its keypoint provider is never used
        settings["keypoints"] = DEFAULT_KEYPOINTS
    return settings


def changed_settings(settings: dict, env_id: str) -> dict:
    """The settings of a group that differ from a default run of its method on ``env_id``."""
    default = run_settings({"env_id": env_id, "method": settings["method"]})
    return {k: v for k, v in settings.items() if v != default[k]}


def _finished_runs(run_dir: Path) -> dict:
    """``{(env id, exp name, "seed<k>"): (config, evaluations, folder)}`` of the finished runs under ``run_dir``."""
    found = {}
    for path in sorted(run_dir.glob("*/*/seed*/eval.json")):
        folder = path.parent
        state_file = folder / "state.json"
        state = json.loads(state_file.read_text()) if state_file.exists() else {}
        if not state.get("finished", False):
            continue
        config = json.loads((folder / "config.json").read_text()) if (folder / "config.json").exists() else state.get("config", {})
        config = {"env_id": path.parts[-4], **config, "exp_name": config.get("exp_name") or path.parts[-3]}
        if "method" not in config:
            print(f"skipped {folder}: its config names no method")
            continue
        evals = with_training_returns(json.loads(path.read_text()), folder / "tb")
        found[config["env_id"], config["exp_name"], folder.name] = (config, evals, str(folder))
    return found


def unfinished_runs(run_dirs: list[Path]) -> list[dict]:
    """The unfinished train_ppo runs under ``run_dirs`` (a ``state.json`` without ``finished``):
    env id, exp name, seed folder, the policy steps of its last checkpoint, its budget
    (``total_steps``) and its latest held-out evaluation (None before the first)."""
    rows = []
    for run_dir in run_dirs:
        for state_file in sorted(run_dir.glob("*/*/seed*/state.json")):
            state = json.loads(state_file.read_text())
            if state.get("finished", False):
                continue
            folder = state_file.parent
            if folder.parts[-3] not in ENV_IDS:  # a folder set aside under the run dir, not a run of a task
                continue
            config = state.get("config", {})
            evals = json.loads((folder / "eval.json").read_text()) if (folder / "eval.json").exists() else state.get("evals", [])
            rows.append({"env_id": folder.parts[-3], "exp_name": config.get("exp_name") or folder.parts[-2], "seed": folder.name,
                         "steps": int(state.get("timesteps", 0)), "total_steps": config.get("total_steps"),
                         "last_eval": evals[-1] if evals else None, "folder": str(folder),
                         "training": latest_training_episodes(folder / "tb")})
    return rows


def latest_training_episodes(tb_dir: Path) -> dict | None:
    """What a run's training episodes did at its latest logged update, from its TensorBoard log:
    ``{"env_steps", "success", "best": {measure: value}}`` (``rollout/success`` and
    ``rollout/best_<measure>``, :mod:`tac_maniskill.rl.episode_measures`); None without a log."""
    scalars = tensorboard_scalars(tb_dir, lambda tag: tag == "rollout/success" or tag.startswith("rollout/best_"))
    if "rollout/success" not in scalars:
        return None
    step, success = scalars["rollout/success"][-1]
    best = {t.removeprefix("rollout/best_"): pts[-1][1] for t, pts in sorted(scalars.items())
            if t.startswith("rollout/best_") and pts[-1][0] == step}
    return {"env_steps": step, "success": success, "best": best}


def with_training_returns(evals: list[dict], tb_dir: Path) -> list[dict]:
    """``evals`` with ``train_return`` filled in where an evaluation lacks it (runs trained
    before train_ppo recorded it): SB3's ``rollout/ep_rew_mean`` (the mean undiscounted return
    of the last 100 training episodes, what train_ppo records) at the last update logged at or
    before the evaluation's step, from the run's TensorBoard log."""
    if all("train_return" in e for e in evals):
        return evals
    points = tensorboard_scalars(tb_dir, lambda tag: tag == "rollout/ep_rew_mean").get("rollout/ep_rew_mean", [])
    out = []
    for e in evals:
        value = scalar_at(points, e["env_steps"])
        out.append(e if "train_return" in e or value is None else {**e, "train_return": round(value, 3)})
    return out


def progress_table(rows: list[dict]) -> str:
    """``in_progress.md``: one line per unfinished run."""
    lines = ["Unfinished runs (not in the results tables until they finish; steps: the last checkpoint's):", "",
             "| task | exp name | seed | policy steps / budget | latest held-out evaluation: steps, greedy / sampled "
             "| training episodes at the latest update: success; best of each progress measure (m, rad) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        e = r["last_eval"]
        sampled = f" / {e['success_rate_sampled']:.3f}" if e and "success_rate_sampled" in e else ""
        last = f"{_steps(e['env_steps'])}: {e['success_rate']:.3f}{sampled}" if e else "none yet"
        budget = _steps(r["total_steps"]) if r["total_steps"] else "?"
        t = r.get("training")
        training = "–" if t is None else (f"{_steps(t['env_steps'])}: {t['success']:.2f}"
                                          + "".join(f"; {k} {v:.3f}" for k, v in t["best"].items()))
        lines.append(f"| {r['env_id']} | {r['exp_name']} | {r['seed']} | {_steps(r['steps'])} / {budget} | {last} | {training} |")
    if not rows:
        lines.append("| – | none | – | – | – | – |")
    return "\n".join(lines) + "\n"


def _committed_runs(out: Path) -> dict:
    """The copies an earlier report wrote to ``<out>/runs/<env id>/<exp name>/seed<k>.json``."""
    found = {}
    for path in committed_run_records(out / "runs"):
        run = json.loads(path.read_text())
        if not (isinstance(run, dict) and "config" in run and "evals" in run):
            raise ValueError(f"{path} is an evaluation history without its run's config (written by an earlier report.py); "
                             f"convert it once with python {CONVERTER}")
        config = {"env_id": path.parts[-3], **run["config"], "exp_name": run["config"].get("exp_name") or path.parts[-2]}
        found[config["env_id"], config["exp_name"], path.stem] = (config, run["evals"], str(path))
    return found


def load_runs(run_dirs: list[Path], out: Path | None = None, sampled_dir: Path | None = None, keep_committed: bool = True) -> dict:
    """Finished runs' evaluation histories, ``{env id: {exp name: Group}}``; with ``out``, each
    run's config and history is also copied to ``<out>/runs/<env id>/<exp name>/seed<k>.json``
    so the results can be committed without the run folders (checkpoints, TensorBoard logs), and
    (``keep_committed``) the copies already there are reported too. A run whose last evaluation
    has no ``success_rate_sampled`` takes it from ``sampled_dir`` when an evaluation of its final
    policy with sampled actions is there (the entry then says ``"sampled_from"``). A ValueError
    names two run folders filed under one name, and a group whose seeds disagree on a setting."""
    found = _committed_runs(out) if out is not None and keep_committed else {}
    live: dict = {}
    for run_dir in run_dirs:
        for key, run in _finished_runs(run_dir).items():
            if key in live:
                raise ValueError(f"{live[key][2]} and {run[2]} are both run {key[2]} of {key[0]} {key[1]!r}: "
                                 "give one of them its own --exp-name")
            live[key] = run
    found.update(live)
    runs: dict = {}
    for (env_id, name, seed), (config, evals, source) in sorted(found.items()):
        if env_id not in ENV_IDS or not evals:
            continue
        extra = sampled_dir / env_id / name / f"{seed}.json" if sampled_dir is not None else None
        if "success_rate_sampled" not in evals[-1] and extra is not None and extra.exists():
            res = json.loads(extra.read_text())
            if res.get("deterministic") is False:
                evals[-1] = {**evals[-1], "success_rate_sampled": res["success_rate"], "sampled_from": str(extra)}
        settings = run_settings(config)
        group = runs.setdefault(env_id, {}).setdefault(name, Group(settings))
        for k, v in settings.items():
            if group.settings[k] != v:
                raise ValueError(f"{env_id} {name!r} holds runs of two configurations: {k}={group.settings[k]!r} in {group.names[0]}, "
                                 f"{k}={v!r} in {source}; give them their own --exp-name")
        group.seeds.append(evals)
        group.names.append(source)
        if out is not None:
            dest = out / "runs" / env_id / name / f"{seed}.json"
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_text(json.dumps({"config": config, "evals": evals}, indent=2) + "\n")
            policy = Path(source) / "final.zip"
            if policy.is_file():  # with its config as the metadata evaluate.py --checkpoint looks for beside a zip
                shutil.copyfile(policy, dest.with_name(f"{seed}.final.zip"))
                dest.with_name(f"{seed}.final.json").write_text(json.dumps(config, indent=2) + "\n")
    return runs


def mean_curve(seeds: list, key: str = "success_rate") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(steps, mean, std)`` over seeds of a success key vs policy steps, each seed's curve
    linearly interpolated on the union of the evaluation steps (held flat past its last one)."""
    seeds = [[e for e in s if key in e] for s in seeds]
    seeds = [s for s in seeds if s]
    if not seeds:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    steps = np.array(sorted({e["env_steps"] for s in seeds for e in s}))
    curves = np.array([np.interp(steps, [e["env_steps"] for e in s], [e[key] for e in s]) for s in seeds])
    return steps, curves.mean(0), curves.std(0)


def steps_to(seeds: list, threshold: float, key: str = "success_rate") -> int | None:
    """Policy steps at which the mean over seeds first reaches ``threshold`` (None: not within
    the runs' budget)."""
    steps, mean, _ = mean_curve(seeds, key)
    hit = np.nonzero(mean >= threshold - 1e-9)[0]
    return int(steps[hit[0]]) if len(hit) else None


def summarise(runs: dict, threshold: float = 0.8) -> dict:
    """Final success per env id and group: ``mean``/``std``/``seeds`` with the policy's most
    likely actions and, over the runs whose last evaluation has it, ``sampled`` (mean, std,
    seeds) with actions sampled from the policy; ``steps_to_<threshold>`` (greedy, and in
    ``sampled``): when the mean curve first reaches ``threshold``, None if never;
    ``train_return`` (over the seeds that recorded it): the training episodes' mean return
    (train_ppo's ``train_return``, the last 100 episodes) at half the budget (``half``) and at
    the end (``end``), the mean over seeds; the group's ``method`` and the ``settings`` in which
    it differs from train_ppo's defaults."""
    out: dict = {}
    key = f"steps_to_{threshold:g}"
    for env_id, groups in runs.items():
        for name, group in groups.items():
            seeds = group.seeds
            finals = [s[-1]["success_rate"] for s in seeds]
            entry = {
                "mean": round(float(np.mean(finals)), 4),
                "std": round(float(np.std(finals)), 4),
                "seeds": len(finals),
                "env_steps": int(min(s[-1]["env_steps"] for s in seeds)),
                key: steps_to(seeds, threshold),
            }
            steps, returns, _ = mean_curve(seeds, "train_return")
            if len(steps):  # the training curve: is a run that missed the threshold still rising?
                entry["train_return"] = {"half": round(float(np.interp(entry["env_steps"] / 2, steps, returns)), 2),
                                         "end": round(float(returns[-1]), 2),
                                         "seeds": sum(any("train_return" in e for e in s) for s in seeds)}
            sampled = [s[-1]["success_rate_sampled"] for s in seeds if "success_rate_sampled" in s[-1]]
            if sampled:
                entry["sampled"] = {"mean": round(float(np.mean(sampled)), 4), "std": round(float(np.std(sampled)), 4), "seeds": len(sampled),
                                    key: steps_to(seeds, threshold, "success_rate_sampled")}
            entry["method"], entry["settings"] = group.settings["method"], changed_settings(group.settings, env_id)
            out.setdefault(env_id, {})[name] = entry
    return out


def load_random(random_dir: Path | None) -> dict:
    """``{env id: {method: success_rate}}`` of ``evaluate_random.py``'s JSONs."""
    found: dict = {}
    if random_dir is None or not random_dir.is_dir():
        return found
    for path in sorted(random_dir.glob("*/*.json")):
        res = json.loads(path.read_text())
        if res.get("env_id") in ENV_IDS and res.get("method") in METHODS:
            found.setdefault(res["env_id"], {})[res["method"]] = {"mean": round(float(res["success_rate"]), 4), "episodes": len(res["results"])}
    return found


def _steps(v) -> str:
    return "not within budget" if v is None else f"{v // 1000}k" if v >= 1000 else str(v)


def _learned(rows: dict) -> dict:
    """The learned groups of a task's summary rows (not the random floor)."""
    return {name: s for name, s in rows.items() if "method" in s}


def table(summary: dict, random: dict | None = None, threshold: float = 0.8) -> str:
    """The results table: per task the four methods' default runs, then the other groups of each
    method, then the random floor (``random_<method>``); groups started from another model's
    weights in a second table. A learned row whose greedy and sampled means are both at or below
    its action space's random row is marked so."""
    random = random or {}
    key = f"steps_to_{threshold:g}"
    header = [f"| task | method | ours: success mean (std) | seeds | sampled actions: mean (std), seeds | steps to {threshold:g} (greedy / sampled) "
              f"| training return, ½ budget → end | env steps | paper |",
              "|---|---|---|---|---|---|---|---|---|"]
    lines = ["PPO from scratch (rows named by a method: train_ppo's defaults, the paper's update; the others are named by their "
             "train_ppo --exp-name, their settings in summary.json; `<method>_minibatch4` / `_minibatch6`: the earlier per-process "
             "update of 120 / 240 samples in minibatches of 4 / 6; `<method>_slipping_latch`: the door's earlier latch, which a hard "
             "pull slipped; `<method>_handle_r0.08`: the door's handle term paid only with the TCP within 8 cm of the lever, "
             "docs/experiments.md):", ""] + header
    from_clone: list[str] = []
    for env_id in ENV_IDS:
        learned = _learned(summary.get(env_id, {}))
        variants = sorted((m for m in learned if m not in METHODS), key=lambda m: (METHODS.index(learned[m]["method"]), m))
        for name in list(METHODS) + variants:
            s = learned.get(name)
            if s and s["settings"].get("init_from"):  # a method's row is from scratch; this one goes to the clones' table
                from_clone.append(_row(env_id, name, s, random, key))
                if name not in METHODS:
                    continue
                s = None
            lines.append(_row(env_id, name, s, random, key))
        for method, r in sorted(random.get(env_id, {}).items(), key=lambda kv: METHODS.index(kv[0])):
            lines.append(f"| {env_id} | random_{method} | {r['mean']:.3f} | – | ({r['episodes']} episodes) | – | – | 0 | – |")
    if from_clone:
        lines += ["", "PPO started from a behaviour clone of the privileged scripted plan (`train_ppo --init-from`; `_demos`: its "
                      "demonstrations kept in every update), per-process update; steps are PPO steps after the clone:", ""] + header + from_clone
    return "\n".join(lines) + "\n"


def _row(env_id: str, name: str, s: dict | None, random: dict, key: str) -> str:
    """A row of :func:`table` (``s`` None: "not run")."""
    paper = PAPER[env_id].get(name)
    paper_s = f"{paper[0]} ({paper[1]})" if paper else "–"
    ours = f"{s['mean']:.3f} ({s['std']:.3f})" if s else "not run"
    sm = s.get("sampled") if s else None
    sampled = f"{sm['mean']:.3f} ({sm['std']:.3f}), {sm['seeds']}" if sm else "–"
    floor = random.get(env_id, {}).get(s["method"] if s else name)
    if s and floor is not None and s["mean"] <= floor["mean"] and (sm is None or sm["mean"] <= floor["mean"]):
        ours += " (not above random)"
    eff = f"{_steps(s[key])} / {_steps(sm[key]) if sm else '–'}" if s and key in s else "–"
    tr = s.get("train_return") if s else None
    trend = f"{tr['half']:.1f} → {tr['end']:.1f}" + (f" ({tr['seeds']} of {s['seeds']} seeds)" if tr["seeds"] < s["seeds"] else "") if tr else "–"
    return (f"| {env_id} | {name} | {ours} | {s['seeds'] if s else 0} | {sampled} | {eff} | {trend} | {s['env_steps'] if s else '–'} "
            f"| {paper_s} |")


def is_per_process_update(s: dict) -> bool:
    """A group that differs from its method's defaults only in the earlier per-process update
    (``--rollout-envs 0``, with the raw observations and rewards of then)."""
    return set(s["settings"]) <= PER_PROCESS_SETTINGS and s["settings"].get("rollout_envs") == 0


def is_clone_ppo(s: dict) -> bool:
    """A group of PPO runs from a clone with its method's keypoints, levels and minibatches."""
    return bool(s["settings"].get("init_from")) and set(s["settings"]) <= CLONE_SETTINGS


def from_scratch_groups(rows: dict, method: str) -> tuple[str | None, str | None]:
    """The names of ``method``'s from-scratch groups among a task's summary rows: the one run
    with train_ppo's defaults (named by the method), and the one differing only in
    ``handle_reward_radius`` (the door's hand-gated handle term); None where there is none."""
    learned = _learned(rows)
    s = learned.get(method)
    plain = method if s and not s["settings"].get("init_from") else None
    gated = next((name for name, v in sorted(learned.items())
                  if v["method"] == method and name != method and set(v["settings"]) == {"handle_reward_radius"}), None)
    return plain, gated


def headline_table(summary: dict, threshold: float = 0.8) -> str:
    """One row per task and method: PPO from scratch with train_ppo's defaults (greedy /
    sampled, seeds, steps to ``threshold``; on the door the runs with only
    ``handle_reward_radius`` set lead, the paper's reward beside them), the random policy on the same variations, the
    earlier per-process-update runs, the best PPO row started from a clone of the scripted plan,
    and the paper's Table I (the README's table)."""
    key = f"steps_to_{threshold:g}"
    lines = [f"| task | method | from scratch: greedy / sampled (seeds) | steps to {threshold:g} (sampled) | random policy "
             "| earlier per-process update: greedy / sampled (seeds) | from a scripted-plan clone + PPO: greedy / sampled (seeds) | paper |",
             "|---|---|---|---|---|---|---|---|"]

    def cell(s: dict | None) -> str:
        if not s:
            return "–"
        sm = s.get("sampled")
        return f"{s['mean']:.3f} / {sm['mean']:.3f} ({s['seeds']})" if sm else f"{s['mean']:.3f} / – ({s['seeds']})"

    for env_id in ENV_IDS:
        rows = summary.get(env_id, {})
        learned = _learned(rows)
        for method in METHODS:
            plain, gated_name = from_scratch_groups(rows, method)
            s = learned[plain] if plain else None
            gated = learned[gated_name] if gated_name else None
            own = {name: v for name, v in sorted(learned.items()) if v["method"] == method and v is not s}
            old = next((v for v in own.values() if is_per_process_update(v)), None)
            clone = max((v for v in own.values() if is_clone_ppo(v)), key=lambda v: v["mean"], default=None)
            rnd = rows.get(f"random_{method}")
            paper = PAPER[env_id].get(method)
            scratch, eff = (cell(s), _steps((s.get("sampled") or {}).get(key))) if s else ("no finished run", "–")
            slipped = learned.get(f"{method}_slipping_latch")
            if not s and slipped:  # the door's runs under its earlier latch, until the current latch has one
                scratch += f" (earlier latch: {cell(slipped)})"
            if gated:  # the door's handle term paid only with the hand on the lever, which leads (docs/experiments.md)
                scratch = (f"hand on the lever ({gated['settings']['handle_reward_radius']:g} m): {cell(gated)}; "
                           f"paper's reward: {scratch}")
                eff = f"{_steps((gated.get('sampled') or {}).get(key))} (paper's reward: {eff})"
            cells = [env_id, method, scratch, eff, f"{rnd['mean']:.3f}" if rnd else "–", cell(old), cell(clone),
                     f"{paper[0]} ({paper[1]})" if paper else "–"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summarise_clones(clone_dir: Path) -> dict:
    """``{env id: {"<method>[, <n> priority levels], <eval keypoints> keypoints[, two-level plan]":
    {mean, std, seeds, sampled, demos_kept, demo_steps}}}`` over the ``pretrain_bc.py`` JSONs in
    ``clone_dir`` (one per seed; the levels named when they are not the task's)."""
    groups: dict = {}
    for path in sorted(clone_dir.glob("*.json")):
        res = json.loads(path.read_text())
        if "success_rate" not in res or res.get("env_id") not in ENV_IDS:
            continue
        key = res["method"]
        levels = res.get("priority_levels")
        if res["method"] != "ee_space" and levels is not None and levels != REGISTRY[res["env_id"]].priority_levels:
            key += f", {levels} priority level{'s' if levels != 1 else ''}"
        key += f", {res.get('eval_keypoints', res['keypoints'])} keypoints"
        if res.get("args", {}).get("two_level_plan"):
            key += ", two-level plan"
        groups.setdefault(res["env_id"], {}).setdefault(key, []).append(res)
    out: dict = {}
    for env_id, kinds in groups.items():
        for key, seeds in kinds.items():
            greedy = [r["success_rate"] for r in seeds]
            sampled = [r["success_rate_sampled"] for r in seeds if "success_rate_sampled" in r]
            out.setdefault(env_id, {})[key] = {
                "mean": round(float(np.mean(greedy)), 4), "std": round(float(np.std(greedy)), 4), "seeds": len(seeds),
                "sampled": {"mean": round(float(np.mean(sampled)), 4), "std": round(float(np.std(sampled)), 4), "seeds": len(sampled)} if sampled else None,
                "demos_kept": [r["demos_kept"] for r in seeds], "demo_steps": [r["demo_steps"] for r in seeds],
            }
    return out


def clone_table(clones: dict) -> str:
    lines = ["| task | behaviour clone of the scripted plan (0 PPO steps) | greedy: mean (std) | seeds | sampled: mean (std) | demonstrations kept per seed |",
             "|---|---|---|---|---|---|"]
    for env_id in ENV_IDS:
        for key, c in sorted(clones.get(env_id, {}).items()):
            sampled = f"{c['sampled']['mean']:.3f} ({c['sampled']['std']:.3f})" if c["sampled"] else "–"
            demos = ", ".join(str(k) for k in c["demos_kept"])
            lines.append(f"| {env_id} | {key} | {c['mean']:.3f} ({c['std']:.3f}) | {c['seeds']} | {sampled} | {demos} |")
    return "\n".join(lines) + "\n"


def plot_curves(runs: dict, out: Path, random: dict | None = None) -> list[Path]:
    """``curves_<env id>.png``: held-out success vs policy steps, mean ± std over seeds per
    group, and each action space's random-policy success as a dashed flat line; below it, where
    the runs recorded it, the training episodes' mean return (``train_return``) of each group,
    which shows whether a curve that stays low is still rising."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    random = random or {}
    paths = []
    for env_id, groups in runs.items():
        returns = {name: mean_curve(group.seeds, "train_return") for name, group in sorted(groups.items())}
        returns = {name: c for name, c in returns.items() if len(c[0])}
        if returns:
            fig, (ax, ax_ret) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, height_ratios=(3, 2))
        else:
            fig, ax = plt.subplots(figsize=(8, 3.5))
        palette = plt.get_cmap("tab10" if len(groups) <= 10 else "tab20").colors  # one colour per group
        colours = {name: palette[k % len(palette)] for k, name in enumerate(sorted(groups))}
        for name, group in sorted(groups.items()):
            steps, mean, std = mean_curve(group.seeds)
            ax.plot(steps, mean, color=colours[name], label=f"{name} ({len(group.seeds)} seeds)")
            ax.fill_between(steps, mean - std, mean + std, color=colours[name], alpha=0.2)
        for method, r in sorted(random.get(env_id, {}).items()):
            ax.axhline(r["mean"], ls="--", lw=1, color=colours.get(method, "grey"), alpha=0.7, label=f"random {method}")
        ax.set_ylabel("success on held-out variations")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(env_id)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))  # beside the axes, off the curves
        if returns:
            for name, (steps, mean, std) in returns.items():
                ax_ret.plot(steps, mean, color=colours[name])
                ax_ret.fill_between(steps, mean - std, mean + std, color=colours[name], alpha=0.2)
            ax_ret.set_ylabel("training return\n(last 100 episodes)")
            ax = ax_ret
        ax.set_xlabel("policy steps")
        fig.tight_layout()
        path = out / f"curves_{env_id}.png"
        fig.savefig(path, dpi=130, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def plot_from_scratch_curves(runs: dict, summary: dict, out: Path, random: dict | None = None) -> list[Path]:
    """``curves_from_scratch_<env id>.png``: the headline's from-scratch groups only, held-out
    success vs policy steps with greedy and sampled actions side by side, mean ± std over seeds,
    one colour per method; on the door the hand-gated handle term solid and the paper's reward
    dotted; each method's random-policy success dashed in its colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    random = random or {}
    colours = dict(zip(METHODS, plt.get_cmap("tab10").colors))
    paths = []
    for env_id, groups in runs.items():
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
        drawn = False
        for method in METHODS:
            plain, gated = from_scratch_groups(summary.get(env_id, {}), method)
            for name, style in ((gated, "-"), (plain, ":" if gated else "-")):
                if not name or name not in groups:
                    continue
                radius = summary[env_id][name]["settings"].get("handle_reward_radius")
                label = f"{method}, hand on the lever ({radius:g} m)" if radius else f"{method}, paper's reward" if gated else method
                for ax, key in zip(axes, ("success_rate", "success_rate_sampled")):
                    steps, mean, std = mean_curve(groups[name].seeds, key)
                    ax.plot(steps, mean, style, color=colours[method], label=f"{label} ({len(groups[name].seeds)} seeds)")
                    ax.fill_between(steps, mean - std, mean + std, color=colours[method], alpha=0.15)
                drawn = True
        if not drawn:
            plt.close(fig)
            continue
        for method, r in sorted(random.get(env_id, {}).items()):
            for ax in axes:
                ax.axhline(r["mean"], ls="--", lw=1, color=colours.get(method, "grey"), alpha=0.7,
                           label=f"random {method}" if ax is axes[0] else None)
        for ax, what in zip(axes, ("greedy", "sampled")):
            ax.set_title(f"{env_id}, from scratch: {what} actions")
            ax.set_xlabel("policy steps")
            ax.set_ylim(-0.02, 1.02)
        axes[0].set_ylabel("success on 15 held-out variations")
        fig.tight_layout()
        fig.legend(*axes[0].get_legend_handles_labels(), fontsize=7, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3)
        path = out / f"curves_from_scratch_{env_id}.png"
        fig.savefig(path, dpi=130, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def main(args: Args) -> dict:
    run_dirs = [args.run_dir] if isinstance(args.run_dir, Path) else list(args.run_dir)
    runs = load_runs(run_dirs, args.out, args.sampled_dir, args.keep_committed)
    if not runs:
        raise FileNotFoundError(f"no finished runs with eval.json under {[str(d) for d in run_dirs]}"
                                + (f" and none in {args.out / 'runs'}" if args.keep_committed else ""))
    args.out.mkdir(parents=True, exist_ok=True)
    summary = summarise(runs, args.threshold)
    random = load_random(args.random_dir)
    for env_id, methods in random.items():
        for method, r in methods.items():
            summary.setdefault(env_id, {})[f"random_{method}"] = r
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    text = table(summary, random, args.threshold)
    if args.clone_dir is not None and args.clone_dir.is_dir():
        clones = summarise_clones(args.clone_dir)
        (args.out / "clones.json").write_text(json.dumps(clones, indent=2) + "\n")
        text += "\n" + clone_table(clones)
    (args.out / "table.md").write_text(text)
    (args.out / "headline.md").write_text(headline_table(summary, args.threshold))
    plot_curves(runs, args.out, random)
    plot_from_scratch_curves(runs, summary, args.out, random)
    progress = progress_table(unfinished_runs(run_dirs))
    (args.out / "in_progress.md").write_text(progress)
    print(text + "\n" + progress)
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
