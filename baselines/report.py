"""Gather training runs into the results table, a JSON summary and learning curves.

    python baselines/report.py --run-dir runs runs/from_bc --out results/ppo

Reads every finished ``<run-dir>/<env id>/<method>/seed<k>/eval.json`` (held-out success vs env
steps, written by ``train_ppo.py``); the final success of a run is its last evaluation. Writes
``<out>/table.md`` (mean (std) over seeds beside the paper's Table I), ``<out>/summary.json``
(``{env id: {method: {mean, std, seeds, env_steps}}}``) and ``<out>/curves_<env id>.png``
(success vs env steps, mean ± std over seeds, every method). TAC Keypoints and Keypoints+Axes
rows are the runs with descriptor keypoints (the paper's setting); runs with ground-truth
keypoints are reported as their own rows, ``<method>-ground_truth``, and so are runs that
started from another model's weights (``train_ppo --init-from``, e.g. a behaviour clone of the
scripted plan): ``<method>-init``. The histories copied to ``<out>/runs/`` by earlier reports
are kept in the table (``--no-keep-committed`` reports only what is under ``--run-dir``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tyro

from tac_maniskill.rl.envs import METHODS
from tac_maniskill.rl.labels import method_label, parse_method_label
from tac_maniskill.tasks import ENV_IDS, REGISTRY

#: Paper Table I: success on 15 held-out variations, mean (std) over 5 seeds (the registry's ``paper``).
PAPER = {env_id: dict(t.paper) for env_id, t in REGISTRY.items()}


@dataclass
class Args:
    run_dir: list[Path] = field(default_factory=lambda: [Path("runs")])
    """folders of ``train_ppo`` runs (``<dir>/<env id>/<label>/seed<k>/``); several may be given"""
    out: Path = Path("results")
    sampled_dir: Path | None = Path("results/ppo/sampled")
    """``<env id>/<label>/seed<k>.json`` from ``evaluate.py --no-deterministic`` on a run's
    final.zip: its sampled-action success, for runs whose own evaluations predate
    ``--eval-sampled``"""
    clone_dir: Path | None = Path("results/ppo/clones")
    """JSONs of ``pretrain_bc.py`` (behaviour clones of the scripted plan, no PPO): a table of
    their held-out success of their own, ``<out>/clones.json``"""
    random_dir: Path | None = Path("results/ppo/random")
    """``<env id>/<method>.json`` from ``evaluate_random.py``: the uniformly random policy's
    success on the same held-out variations, ``random_<method>`` rows and flat lines"""
    threshold: float = 0.8
    """sample efficiency: the policy steps at which a method's mean held-out success first
    reaches this (``steps_to_<threshold>``)"""
    keep_committed: bool = True
    """also report the histories already copied to ``<out>/runs/`` by an earlier report (runs
    whose folders are gone, e.g. from an earlier session); a finished run found under
    --run-dir replaces its copy"""


def _finished_histories(run_dir: Path) -> dict:
    """``{(env id, label, "seed<k>"): evaluations}`` of the finished runs under ``run_dir``."""
    found = {}
    for path in sorted(run_dir.glob("*/*/seed*/eval.json")):
        env_id, method, seed = path.parts[-4], path.parts[-3], path.parts[-2]
        state_file = path.parent / "state.json"
        finished = state_file.exists() and json.loads(state_file.read_text()).get("finished", False)
        if finished:
            found[env_id, method, seed] = json.loads(path.read_text())
    return found


def load_runs(run_dirs: list[Path], out: Path | None = None, sampled_dir: Path | None = None, keep_committed: bool = True) -> dict:
    """Finished runs' evaluation histories by env id and method; with ``out``, each is also
    copied to ``<out>/runs/<env id>/<method>/seed<k>.json`` so the results can be committed
    without the run folders (checkpoints, TensorBoard logs), and (``keep_committed``) the
    copies already there are reported too. A run whose last evaluation has no
    ``success_rate_sampled`` takes it from ``sampled_dir`` when an evaluation of its final
    policy with sampled actions is there (the entry then says ``"sampled_from"``)."""
    histories: dict = {}
    if out is not None and keep_committed:
        for path in sorted((out / "runs").glob("*/*/seed*.json")):
            histories[path.parts[-3], path.parts[-2], path.stem] = json.loads(path.read_text())
    for run_dir in run_dirs:
        histories.update(_finished_histories(run_dir))
    runs: dict = {}
    for (env_id, method, seed), evals in sorted(histories.items()):
        try:
            parse_method_label(method)
        except ValueError:
            continue
        if env_id not in ENV_IDS or not evals:
            continue
        extra = sampled_dir / env_id / method / f"{seed}.json" if sampled_dir is not None else None
        if "success_rate_sampled" not in evals[-1] and extra is not None and extra.exists():
            res = json.loads(extra.read_text())
            if res.get("deterministic") is False:
                evals[-1] = {**evals[-1], "success_rate_sampled": res["success_rate"], "sampled_from": str(extra)}
        runs.setdefault(env_id, {}).setdefault(method, []).append(evals)
        if out is not None:
            dest = out / "runs" / env_id / method / f"{seed}.json"
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_text(json.dumps(evals, indent=2) + "\n")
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
    """Final success per env id and method: ``mean``/``std``/``seeds`` with the policy's most
    likely actions and, over the runs whose last evaluation has it, ``sampled`` (mean, std,
    seeds) with actions sampled from the policy; ``steps_to_<threshold>`` (greedy, and in
    ``sampled``): when the mean curve first reaches ``threshold``, None if never."""
    out: dict = {}
    key = f"steps_to_{threshold:g}"
    for env_id, methods in runs.items():
        for method, seeds in methods.items():
            finals = [s[-1]["success_rate"] for s in seeds]
            entry = {
                "mean": round(float(np.mean(finals)), 4),
                "std": round(float(np.std(finals)), 4),
                "seeds": len(finals),
                "env_steps": int(min(s[-1]["env_steps"] for s in seeds)),
                key: steps_to(seeds, threshold),
            }
            sampled = [s[-1]["success_rate_sampled"] for s in seeds if "success_rate_sampled" in s[-1]]
            if sampled:
                entry["sampled"] = {"mean": round(float(np.mean(sampled)), 4), "std": round(float(np.std(sampled)), 4), "seeds": len(sampled),
                                    key: steps_to(seeds, threshold, "success_rate_sampled")}
            out.setdefault(env_id, {})[method] = entry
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


def table(summary: dict, random: dict | None = None, threshold: float = 0.8) -> str:
    """The results table: per task the four methods, then their variants, then the random
    floor (``random_<method>``); a learned row whose greedy and sampled means are both at or
    below its action space's random row is marked so."""
    random = random or {}
    key = f"steps_to_{threshold:g}"
    header = [f"| task | method | ours: success mean (std) | seeds | sampled actions: mean (std), seeds | steps to {threshold:g} (greedy / sampled) "
              f"| env steps | paper |",
              "|---|---|---|---|---|---|---|---|"]
    lines = ["PPO from scratch (rows without a suffix: train_ppo's defaults, the paper's update; `+minibatch4` / `+minibatch6`: "
             "the earlier per-process update of 120 / 240 samples in minibatches of 4 / 6):", ""] + header
    from_clone: list[str] = []
    for env_id in ENV_IDS:
        variants = sorted((m for m in summary.get(env_id, {}) if m not in METHODS and not m.startswith("random_")),
                          key=lambda m: (METHODS.index(parse_method_label(m)[0]), m))
        for method in list(METHODS) + variants:
            rows = from_clone if parse_method_label(method).init else lines
            s = summary.get(env_id, {}).get(method)
            paper = PAPER[env_id].get(method)
            paper_s = f"{paper[0]} ({paper[1]})" if paper else "–"
            ours = f"{s['mean']:.3f} ({s['std']:.3f})" if s else "not run"
            sm = s.get("sampled") if s else None
            sampled = f"{sm['mean']:.3f} ({sm['std']:.3f}), {sm['seeds']}" if sm else "–"
            floor = random.get(env_id, {}).get(parse_method_label(method)[0])
            if s and floor is not None and s["mean"] <= floor["mean"] and (sm is None or sm["mean"] <= floor["mean"]):
                ours += " (not above random)"
            eff = f"{_steps(s[key])} / {_steps(sm[key]) if sm else '–'}" if s and key in s else "–"
            rows.append(f"| {env_id} | {method} | {ours} | {s['seeds'] if s else 0} | {sampled} | {eff} | {s['env_steps'] if s else '–'} | {paper_s} |")
        for method, r in sorted(random.get(env_id, {}).items(), key=lambda kv: METHODS.index(kv[0])):
            lines.append(f"| {env_id} | random_{method} | {r['mean']:.3f} | – | ({r['episodes']} episodes) | – | 0 | – |")
    if from_clone:
        lines += ["", "PPO started from a behaviour clone of the privileged scripted plan (`-init`; `-demos`: its demonstrations "
                      "kept in every update), per-process update; steps are PPO steps after the clone:", ""] + header + from_clone
    return "\n".join(lines) + "\n"


def headline_table(summary: dict, threshold: float = 0.8) -> str:
    """One row per task and method: PPO from scratch with train_ppo's defaults (greedy /
    sampled, seeds, steps to ``threshold``), the random policy on the same variations, the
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
        for method in METHODS:
            s = rows.get(method)
            old = next((v for m, v in rows.items() if m.startswith(method + "+minibatch")), None)
            clones = [v for m, v in rows.items() if m.startswith(method + "-init")]
            clone = max(clones, key=lambda v: v["mean"], default=None)
            rnd = rows.get(f"random_{method}")
            paper = PAPER[env_id].get(method)
            scratch, eff = (cell(s), _steps((s.get("sampled") or {}).get(key))) if s else ("no finished run", "–")
            cells = [env_id, method, scratch, eff, f"{rnd['mean']:.3f}" if rnd else "–", cell(old), cell(clone),
                     f"{paper[0]} ({paper[1]})" if paper else "–"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summarise_clones(clone_dir: Path) -> dict:
    """``{env id: {"<method>, <eval keypoints>": {mean, std, seeds, sampled, demos_kept,
    demo_steps}}}`` over the ``pretrain_bc.py`` JSONs in ``clone_dir`` (one per seed)."""
    groups: dict = {}
    for path in sorted(clone_dir.glob("*.json")):
        res = json.loads(path.read_text())
        if "success_rate" not in res or res.get("env_id") not in ENV_IDS:
            continue
        label = method_label(res["method"], env_id=res["env_id"], priority_levels=res.get("priority_levels"))
        key = f"{label}, {res.get('eval_keypoints', res['keypoints'])} keypoints"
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
    method, and each action space's random-policy success as a dashed flat line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    random = random or {}
    paths = []
    for env_id, methods in runs.items():
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for method, seeds in sorted(methods.items()):
            steps, mean, std = mean_curve(seeds)
            ax.plot(steps, mean, label=f"{method} ({len(seeds)} seeds)")
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        for k, (method, r) in enumerate(sorted(random.get(env_id, {}).items())):
            ax.axhline(r["mean"], ls="--", lw=1, color=f"C{k % 10}", alpha=0.7, label=f"random {method}")
        ax.set_xlabel("policy steps")
        ax.set_ylabel("success on held-out variations")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(env_id)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))  # beside the axes, off the curves
        fig.tight_layout()
        path = out / f"curves_{env_id}.png"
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
    print(text)
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
