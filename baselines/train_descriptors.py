"""Train the dense-descriptor network (Dense Object Nets) of one object family on its captured
multi-view data, on the CPU.

    python baselines/capture_views.py --family door            # once: data/multiview/door/
    python baselines/train_descriptors.py --family door        # -> runs/descriptors/door/, assets/descriptors/door.pt

Runs in the background and survives interruption::

    nohup .venv/bin/python baselines/train_descriptors.py --family door > runs/descriptors/door.log 2>&1 &
    # interrupted? the same command resumes from runs/descriptors/door/train_state.pt

* tqdm progress bar; TensorBoard scalars and a false-colour descriptor image under
  ``runs/descriptors/<family>/tb`` (``tensorboard --logdir runs/descriptors``);
* a training checkpoint (model, optimiser, schedule, RNG states, iteration) every
  ``--checkpoint-every`` iterations and on Ctrl-C / time-out; the same command resumes from it
  (``--no-resume`` starts over);
* ``--init-from F.pt`` starts a new run from an exported model of the same family and shape
  (e.g. going on with more captured objects; its schedule starts afresh at ``--lr``);
* the finished model is exported to ``--export`` (default ``assets/descriptors/<family>.pt``,
  fp16 weights) with its training provenance.

Defaults (chosen to train in ~15-25 minutes on one CPU thread at 128x128): 3000 iterations of
4 image pairs, 1000 matches per pair with one masked, one background and one *local*
non-match each (local: 4-16 px from the true match), half the match candidates drawn from the
family's small keypoint part (``FamilySpec.focus_links``: the door handle, the button cap;
uniform over the object they get ~1% of the matches), margin 0.5 (reference), width 16, Adam lr
1e-3 with cosine decay to 1e-5 (the reference uses 1e-4 for ~3500 iterations on a GPU; at that
rate this budget does not converge), weight decay 1e-4, and D = 8. The reference uses D = 3
(``--descriptor-dim 3 --local-per-match 0`` gives that setting): on the button family, D = 3
without local non-matches reached 60% of training-view keypoints within 2 cm after 3000
iterations, D = 8 with them 84% after 1000. ``--max-minutes`` stops (and exports) early when
the wall-clock budget is spent.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import tyro
from tqdm import tqdm

from tac_maniskill.keypoints.capture import list_scenes, load_scene
from tac_maniskill.keypoints.descriptor_net import DescriptorNet, save_checkpoint
from tac_maniskill.keypoints.losses import pixelwise_contrastive_loss, sample_pair_pixels
from tac_maniskill.keypoints.descriptor_net import descriptor_to_rgb


@dataclass
class Args:
    family: str = "door"  #: button | block | door
    data: Path | None = None  #: default data/multiview/<family>
    run_dir: Path | None = None  #: default runs/descriptors/<family>
    export: Path | None = None  #: default assets/descriptors/<family>.pt
    reference: Path | None = None  #: reference annotation folder for the keypoint metric (default assets/<family>/)
    iterations: int = 3000
    pairs_per_iteration: int = 4
    descriptor_dim: int = 8
    width: int = 16
    margin: float = 0.5
    n_matches: int = 1000
    masked_per_match: int = 1
    background_per_match: int = 1
    nonmatch_min_pixels: float = 3.0
    local_per_match: int = 1  #: local non-matches per match (ring of local_min..local_max px around the true match)
    local_min: float = 4.0
    local_max: float = 16.0
    focus_fraction: float = 0.5  #: share of match candidates drawn from the family's focus links (door handle, button cap)
    lr: float = 1e-3
    min_lr: float = 1e-5
    weight_decay: float = 1e-4
    checkpoint_every: int = 250
    eval_every: int = 250
    max_minutes: float = 30.0
    threads: int = 1
    seed: int = 0
    resume: bool = True
    init_from: Path | None = None  #: start a new run from these weights (an exported .pt of the same family, D and width), e.g. to go on on more data


class MultiViewData:
    """All captured scenes of a family in memory (as torch tensors)."""

    def __init__(self, folder: Path, focus_links: tuple[str, ...] | None = None):
        self.scenes = []
        for path in list_scenes(folder):
            d = load_scene(path)
            focus = None
            if focus_links:
                ids = [int(i) for n, i in zip(d["link_names"], d["link_ids"]) if str(n) in focus_links]
                focus = torch.from_numpy(np.isin(d["segmentation"], ids))
            self.scenes.append({
                "rgb": torch.from_numpy(d["rgb"]),
                "depth": torch.from_numpy(d["depth"]),
                "mask": torch.from_numpy(d["mask"]),
                "K": torch.from_numpy(d["K"]),
                "E": torch.from_numpy(d["E"]),
                "keypoints": torch.from_numpy(d["keypoints"]),
                "focus": focus,
            })
        self.n_views = sum(len(s["rgb"]) for s in self.scenes)

    def pair(self, rng: np.random.Generator) -> tuple[dict, int, int]:
        s = self.scenes[int(rng.integers(len(self.scenes)))]
        a, b = rng.choice(len(s["rgb"]), size=2, replace=False)
        return s, int(a), int(b)


def sample_batch(data: MultiViewData, args: Args, rng: np.random.Generator, gen: torch.Generator):
    images, samples = [], []
    while len(samples) < args.pairs_per_iteration:
        s, a, b = data.pair(rng)
        ps = sample_pair_pixels(s["depth"][a], s["mask"][a], s["K"][a], s["E"][a], s["depth"][b], s["mask"][b], s["K"][b], s["E"][b],
                                args.n_matches, args.masked_per_match, args.background_per_match, args.nonmatch_min_pixels, gen,
                                args.local_per_match, (args.local_min, args.local_max),
                                None if s["focus"] is None else s["focus"][a], args.focus_fraction)
        if ps.n_matches < 50:
            continue  # views that barely overlap
        images += [s["rgb"][a], s["rgb"][b]]
        samples.append(ps)
    return torch.stack(images), samples


@torch.no_grad()
def evaluate(net: DescriptorNet, data: MultiViewData, reference=None, n_pairs: int = 24, n_points: int = 200, seed: int = 123) -> dict[str, float]:
    """Correspondence accuracy on fixed view pairs: for true matches a -> b, the argmin of the
    descriptor distance over b's object pixels; pixel error median and fraction within 3 / 6 px."""
    net.eval()
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    errs = []
    for _ in range(n_pairs):
        s, a, b = data.pair(rng)
        ps = sample_pair_pixels(s["depth"][a], s["mask"][a], s["K"][a], s["E"][a], s["depth"][b], s["mask"][b], s["K"][b], s["E"][b], n_points, generator=gen)
        if ps.n_matches == 0:
            continue
        desc = net(torch.stack([s["rgb"][a], s["rgb"][b]]))
        da = desc[0].reshape(desc.shape[1], -1)[:, ps.match_a[:, 1] * 128 + ps.match_a[:, 0]].T
        rows, cols = torch.nonzero(s["mask"][b], as_tuple=True)
        db = desc[1][:, rows, cols].T
        best = torch.cdist(da, db).argmin(1)
        found = torch.stack([cols[best], rows[best]], 1)
        errs.append((found - ps.match_b).float().norm(dim=1))
    e = torch.cat(errs)
    out = {"median_px": float(e.median()), "within_3px": float((e <= 3).float().mean()), "within_6px": float((e <= 6).float().mean())}
    if reference is not None:
        out.update(keypoint_eval(net, data, reference))
    net.train()
    return out


@torch.no_grad()
def keypoint_eval(net: DescriptorNet, data: MultiViewData, reference) -> dict[str, float]:
    """Cross-object keypoint error on the training scenes' policy-camera views (view 0): the
    family's reference pixels matched into each (argmin over the object mask), lifted with
    depth, against the scene's semantic points."""
    from tac_maniskill.keypoints.geometry import lift_pixels

    desc_ref = net(torch.from_numpy(reference.image)[None])[0]
    px = torch.as_tensor(reference.pixels, dtype=torch.long)
    ref = desc_ref[:, px[:, 1], px[:, 0]].T
    errs = []
    for s in data.scenes:
        d = net(s["rgb"][:1])[0]
        m = s["mask"][0] & (s["depth"][0] > 0)
        rows, cols = torch.nonzero(m, as_tuple=True)
        best = torch.cdist(ref, d[:, rows, cols].T).argmin(1)
        pts = lift_pixels(torch.stack([cols[best], rows[best]], 1), s["depth"][0], s["K"][0], s["E"][0])
        errs.append((pts - s["keypoints"]).norm(dim=1))
    e = torch.cat(errs) * 100
    return {"kp_within_2cm": float((e <= 2).float().mean()), "kp_median_cm": float(e.median())}


def initial_weights(args: Args) -> dict[str, torch.Tensor] | None:
    """The fp32 weights of ``--init-from`` (None without it); the checkpoint must be of the same
    family, descriptor dimension and width (``SystemExit`` naming the mismatch otherwise)."""
    if args.init_from is None:
        return None
    from tac_maniskill.keypoints.descriptor_net import DescriptorCheckpointError, load_checkpoint

    try:
        init, _ = load_checkpoint(args.init_from, family=args.family, descriptor_dim=args.descriptor_dim)
    except (DescriptorCheckpointError, FileNotFoundError) as exc:
        raise SystemExit(f"--init-from {args.init_from}: {exc}") from exc
    if init.config["width"] != args.width:
        raise SystemExit(f"--init-from {args.init_from}: width {init.config['width']}, but --width {args.width}")
    return {k: v.float() for k, v in init.state_dict().items()}


def main(args: Args) -> Path:
    torch.set_num_threads(args.threads)
    data_dir = args.data or Path("data/multiview") / args.family
    run_dir = args.run_dir or Path("runs/descriptors") / args.family
    export = args.export or Path("assets/descriptors") / f"{args.family}.pt"
    run_dir.mkdir(parents=True, exist_ok=True)
    state_path = run_dir / "train_state.pt"

    from tac_maniskill.keypoints.capture import FAMILIES

    init = initial_weights(args)  # checked before the data are read
    data = MultiViewData(data_dir, FAMILIES[args.family].focus_links)
    try:
        from tac_maniskill.keypoints.reference import load_reference

        reference = load_reference(args.reference if args.reference is not None else args.family, family=args.family)
    except (FileNotFoundError, ValueError):
        reference = None  # no reference annotated yet: correspondence metrics only
    torch.manual_seed(args.seed)
    net = DescriptorNet(args.descriptor_dim, args.width)
    if init is not None:
        net.load_state_dict(init)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=args.iterations, eta_min=args.min_lr)
    rng = np.random.default_rng(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    it, elapsed = 0, 0.0
    if args.resume and state_path.exists():
        st = torch.load(state_path, map_location="cpu", weights_only=False)
        if st["args"]["family"] != args.family or st["args"]["descriptor_dim"] != args.descriptor_dim or st["args"]["width"] != args.width:
            raise SystemExit(f"{state_path} is a run with other settings ({st['args']}); use --no-resume or another --run-dir")
        net.load_state_dict(st["net"])
        opt.load_state_dict(st["opt"])
        sched.load_state_dict(st["sched"])
        rng.bit_generator.state = st["rng"]
        gen.set_state(st["gen"])
        torch.set_rng_state(st["torch_rng"])
        it, elapsed = st["iteration"], st["elapsed_s"]
        print(f"resumed {state_path} at iteration {it} ({elapsed / 60:.1f} min trained)")

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))
    t_start = time.time() - elapsed

    def save_state():
        torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(), "rng": rng.bit_generator.state,
                    "gen": gen.get_state(), "torch_rng": torch.get_rng_state(), "iteration": it, "elapsed_s": time.time() - t_start,
                    "args": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()}}, state_path.with_suffix(".tmp"))
        state_path.with_suffix(".tmp").replace(state_path)

    stop = {"flag": False}

    def on_signal(signum, frame):  # finish the iteration, checkpoint, exit
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    ref_view = data.scenes[0]["rgb"][:1]
    bar = tqdm(total=args.iterations, initial=it, desc=f"train {args.family}", unit="it", dynamic_ncols=True, mininterval=5.0)
    net.train()
    last_eval = {}
    while it < args.iterations and not stop["flag"]:
        if (time.time() - t_start) / 60.0 > args.max_minutes:
            print(f"time budget of {args.max_minutes} min spent at iteration {it}")
            break
        images, samples = sample_batch(data, args, rng, gen)
        desc = net(images)
        losses, parts = [], []
        for k, ps in enumerate(samples):
            loss, st = pixelwise_contrastive_loss(desc[2 * k], desc[2 * k + 1], ps, margin=args.margin)
            losses.append(loss)
            parts.append(st)
        loss = torch.stack(losses).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        it += 1
        bar.update(1)
        if it % 25 == 0:
            writer.add_scalar("loss/total", float(loss), it)
            for key in parts[0]:
                writer.add_scalar(f"loss/{key}", float(np.mean([p[key] for p in parts])), it)
            writer.add_scalar("lr", sched.get_last_lr()[0], it)
            bar.set_postfix(loss=f"{float(loss):.3f}", match=f"{np.mean([p['match'] for p in parts]):.3f}", **{k: f"{v:.2f}" for k, v in last_eval.items()})
        if it % args.eval_every == 0 or it == args.iterations:
            last_eval = evaluate(net, data, reference)
            for key, v in last_eval.items():
                writer.add_scalar(f"eval/{key}", v, it)
            with torch.no_grad():
                net.eval()
                img = descriptor_to_rgb(net(ref_view)[0])
                net.train()
            writer.add_image("descriptors/scene0_view0", torch.from_numpy(img).permute(2, 0, 1), it)
        if it % args.checkpoint_every == 0:
            save_state()
    bar.close()
    save_state()
    wall = time.time() - t_start
    final_eval = evaluate(net, data, reference)
    info = {"args": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()}, "iterations": it, "train_wall_s": round(wall, 1),
            "n_views": data.n_views, "n_scenes": len(data.scenes), "eval": final_eval, "torch": torch.__version__,
            "command": "python baselines/train_descriptors.py " + (" ".join(sys.argv[1:]) or f"--family {args.family}")}
    net.eval()
    if it >= args.iterations or not stop["flag"]:
        save_checkpoint(export, net, args.family, info, half=True)
        (run_dir / "export_info.json").write_text(json.dumps(info, indent=1) + "\n")
        print(f"exported {export} after {it} iterations, {wall / 60:.1f} min: {final_eval}")
    else:
        print(f"interrupted at iteration {it}; rerun the same command to resume")
    writer.close()
    return export


if __name__ == "__main__":
    main(tyro.cli(Args))
