"""Accuracy and speed of the dense-descriptor keypoints on the held-out test variations.

    python baselines/bench_keypoints.py --out results/keypoints/bench.json

For every task (and the door's "complex" and "config_a" handle families; ``--groups`` also
takes "config_b" and each task's "varied" shape group, e.g. ``TAC-DoorOpen-v1/varied``) and
each of its 15 test variations, ``--seeds`` resets (random object poses); per image the provider
(``DescriptorKeypoints``, the shipped checkpoint and reference) finds the keypoints in the
task's policy camera, and each is compared with the generator's semantic point (3D error, cm).
``--checkpoint`` / ``--reference`` measure another model and reference of the groups' family,
e.g. the door descriptors trained on the ``varied`` shapes::

    python baselines/bench_keypoints.py --groups TAC-DoorOpen-v1/varied --checkpoint assets/descriptors/door_varied.pt \
        --reference assets/door_varied --figure-dir results/varied --figure-suffix _varied_descriptors --out results/varied/descriptor_keypoints_door_varied_trained.json

Per env id it prints and writes ``within_1cm``, ``within_2cm``, ``within_5cm`` (fractions of
keypoints), ``median_cm``, ``ms_per_image`` (network + matching per 128x128 image, median, on
``--threads`` CPU threads; rendering excluded and reported as ``render_ms``), per-keypoint
numbers, and:

* ``oracle``: the error of the best possible pixel (the object pixel whose depth point is
  nearest the semantic point): the floor of any method that lifts one pixel with depth;
* ``axes``: angle error (degrees) of object axes estimated from the segmented point cloud,
  per method, against the object state's axes.

``--figures`` writes PNG overlays to ``results/keypoints/``: the reference image with its pixels
beside test images with the found pixels (circles) and the best possible pixels (crosses), and
the false-colour descriptor images.
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import tyro
from tqdm import tqdm

import tac_maniskill  # noqa: F401
from tac_maniskill.keypoints.axes import AXES_METHODS, axes_angle_error_deg, estimate_axes_from_camera
from tac_maniskill.keypoints.descriptor_net import descriptor_colour_basis, descriptor_to_rgb
from tac_maniskill.keypoints.descriptor_provider import DescriptorKeypoints
from tac_maniskill.keypoints.geometry import backproject, camera_to_world, pixel_centres

GROUPS = {
    "TAC-ButtonPress-v1": ("button", {}),
    "TAC-BlockTumble-v1": ("block", {}),
    "TAC-DoorOpen-v1": ("door", {"handle_family": "simple"}),
    "TAC-DoorOpen-v1/complex": ("door", {"handle_family": "complex"}),
    "TAC-DoorOpen-v1/config_a": ("door", {"handle_family": "config_a"}),
    "TAC-DoorOpen-v1/config_b": ("door", {"handle_family": "config_b"}),
    "TAC-ButtonPress-v1/varied": ("button", {"variation_group": "varied"}),
    "TAC-BlockTumble-v1/varied": ("block", {"variation_group": "varied"}),
    "TAC-DoorOpen-v1/varied": ("door", {"handle_family": "varied"}),
}
DEFAULT_GROUPS = ("TAC-ButtonPress-v1", "TAC-BlockTumble-v1", "TAC-DoorOpen-v1", "TAC-DoorOpen-v1/complex", "TAC-DoorOpen-v1/config_a")


@dataclass
class Args:
    out: Path = Path("results/keypoints/bench.json")
    groups: tuple[str, ...] = DEFAULT_GROUPS
    seeds: int = 2  #: resets per test variation
    variations: int = 15
    split: str = "test"  #: test (held out) | train: a validation set for choices such as the reference image
    first_variation: int = 0  #: variations first_variation .. first_variation + variations - 1 of the split
    checkpoint_dir: Path | None = None  #: default assets/descriptors
    reference_root: Path | None = None  #: default assets (reference in <root>/<family>/)
    checkpoint: Path | None = None  #: one descriptor model for every group (groups of one family), e.g. assets/descriptors/door_varied.pt
    reference: Path | None = None  #: one reference folder for every group (groups of one family), e.g. assets/door_varied
    views: bool = True  #: average the reference descriptors over the reference's more_views (--no-views: the first reference only)
    topk: int = 1
    mask: str = "keypoint_link"  #: where the argmin may land: keypoint_link | object | none (the provider's default first)
    surface_offset: bool = True  #: add the reference's surface-to-semantic-point offsets (object frame)
    axes: str = "state"  #: object axes the provider uses (for surface offsets): state | estimate
    threads: int = 1
    figures: bool = True
    figure_dir: Path = Path("results/keypoints")
    n_figure_images: int = 5
    figure_suffix: str = ""  #: appended to each figure's name (e.g. _varied_descriptors: beside the shipped model's figure)
    update: bool = False  #: keep the groups already in --out and replace only those run now (e.g. after changing one family's reference)


def _fractions(errs_cm: np.ndarray) -> dict[str, float]:
    finite = np.where(np.isfinite(errs_cm), errs_cm, np.inf)
    return {
        "within_1cm": float(np.mean(finite <= 1.0)),
        "within_2cm": float(np.mean(finite <= 2.0)),
        "within_5cm": float(np.mean(finite <= 5.0)),
        "median_cm": float(np.median(finite)),
    }


def _oracle(cam: dict, gt: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Per keypoint: the distance (cm) of the nearest object depth point and its pixel."""
    depth, mask = cam["depth"][0], cam["mask"][0]
    ok = mask & (depth > 0) & (depth < 5.0)
    rows, cols = torch.nonzero(ok, as_tuple=True)
    if len(rows) == 0:
        return np.full(len(gt), np.inf), np.full((len(gt), 2), -1)
    pix = torch.stack([cols, rows], 1)
    world = camera_to_world(backproject(pixel_centres(pix), depth[rows, cols], cam["K"][0]), cam["E"][0])
    d, idx = torch.cdist(gt.float(), world).min(1)
    return d.numpy() * 100.0, pix[idx].numpy()


def bench_group(label: str, args: Args):
    family, kwargs = GROUPS[label]
    env_id = label.split("/")[0]
    ckpt = args.checkpoint or ((args.checkpoint_dir / f"{family}.pt") if args.checkpoint_dir else None)
    ref = args.reference or ((args.reference_root / family) if args.reference_root else None)
    provider = DescriptorKeypoints(family, checkpoint=ckpt, reference=ref, topk=args.topk, mask=args.mask, on_invalid="nan",
                                   surface_offset=args.surface_offset, axes=args.axes, views=args.views)
    names = provider.names
    errs, oracle, ms, render_ms, invalid = [], [], [], [], 0
    axes_err = {m: [] for m in AXES_METHODS}
    pix_err = []
    per_image = []
    samples = []
    ref_axes = torch.as_tensor(provider.reference.object_axes, dtype=torch.float32) if provider.reference.object_axes is not None else None
    colour_basis = descriptor_colour_basis(provider.reference_descriptor_image, _reference_object_mask(provider))
    bar = tqdm(total=args.variations * args.seeds, desc=label, unit="img", leave=False)
    for v in range(args.first_variation, args.first_variation + args.variations):
        env = gym.make(env_id, obs_mode="rgb+depth+segmentation", split=args.split, variation=v, **kwargs)
        u = env.unwrapped
        for s in range(args.seeds):
            obs, _ = env.reset(seed=10_000 + 97 * v + s)
            pts = provider(u, obs)
            res = provider.last
            gt = u.semantic_keypoints()[0].cpu()
            e = (pts[0].cpu() - gt).norm(dim=1).numpy() * 100.0
            invalid += int((~res.valid[0]).sum())
            errs.append(e)
            per_image.append({"variation": v, "reset": s, "error_cm": {n: round(float(x), 2) for n, x in zip(names, e)}}
                             | ({} if res.view is None else {"reference_view": int(res.view[0])}))
            cam = provider.last_images
            o_cm, o_pix = _oracle(cam, gt)
            oracle.append(o_cm)
            pix_err.append(np.linalg.norm(res.pixels[0].numpy() - o_pix, axis=1))
            ms.append(res.timing_ms["network"] + res.timing_ms["match"])
            t = time.perf_counter()
            provider.images(u, None)  # the render path (state obs): time a render of the camera
            render_ms.append((time.perf_counter() - t) * 1000)
            true_axes = u.object_axes()[:1].cpu()
            for m in AXES_METHODS:
                est = estimate_axes_from_camera(cam, method=m, reference_axes=ref_axes)
                axes_err[m].append(axes_angle_error_deg(est, true_axes)[0].numpy())
            if len(samples) < args.n_figure_images and s == 0:
                samples.append({"rgb": cam["rgb"][0].numpy(), "found": res.pixels[0].numpy(), "best": o_pix, "err": e,
                                "desc": descriptor_to_rgb(provider.last_descriptors[0], cam["mask"][0], colour_basis), "variation": v})
            bar.update(1)
        env.close()
    bar.close()
    E = np.stack(errs)  # (N, K)
    O = np.stack(oracle)
    out = {
        "family": family,
        "env_kwargs": kwargs,
        "reference_views": len(provider.references),
        "n_images": int(E.shape[0]),
        "n_keypoints": int(E.size),
        **_fractions(E.ravel()),
        "ms_per_image": float(statistics.median(ms)),
        "render_ms": float(statistics.median(render_ms)),
        "invalid_fraction": invalid / E.size,
        "median_pixel_error_vs_best": float(np.median(np.concatenate(pix_err))),
        "per_keypoint": {n: _fractions(E[:, k]) for k, n in enumerate(names)},
        "oracle": _fractions(O.ravel()),
        "oracle_per_keypoint": {n: _fractions(O[:, k]) for k, n in enumerate(names)},
        "axes": {m: {"mean_deg": float(np.mean(a)), "median_deg": float(np.median(a)), "max_deg": float(np.max(a)),
                     "per_axis_mean_deg": np.mean(np.stack(a), axis=0).round(3).tolist()} for m, a in axes_err.items()},
        "axes_state_error_deg": 0.0,
        "per_image": per_image,  # which doors and views the errors come from
    }
    return out, samples, provider


def _reference_object_mask(provider: DescriptorKeypoints) -> torch.Tensor | None:
    """The reference image's object mask, re-rendered from the annotation's provenance
    (None when the annotation does not say where the image came from)."""
    a = provider.reference.annotation
    if "env_id" not in a:
        return None
    if not hasattr(provider, "_ref_mask"):
        env = gym.make(a["env_id"], obs_mode="state", split=a.get("split", "train"), variation=a["variation"], **a.get("env_kwargs", {}))
        env.reset(seed=a["reset_seed"])
        from tac_maniskill.keypoints.capture import render_camera

        provider._ref_mask = render_camera(env.unwrapped)["mask"][0]
        env.close()
    return provider._ref_mask


def figure(label: str, provider: DescriptorKeypoints, samples: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = provider.reference
    n = 1 + len(samples)
    fig, axs = plt.subplots(2, n, figsize=(2.4 * n, 5.0))
    colors = plt.cm.tab10(np.linspace(0, 1, 10))[: len(ref.names)] if len(ref.names) <= 10 else plt.cm.tab20(np.linspace(0, 1, len(ref.names)))
    axs[0, 0].imshow(ref.image)
    axs[0, 0].scatter(ref.pixels[:, 0], ref.pixels[:, 1], c=colors, s=18, edgecolors="white", linewidths=0.5)
    axs[0, 0].set_title("reference", fontsize=8)
    mask_ref = _reference_object_mask(provider)
    axs[1, 0].imshow(descriptor_to_rgb(provider.reference_descriptor_image, mask_ref, descriptor_colour_basis(provider.reference_descriptor_image, mask_ref)))
    axs[1, 0].set_title("reference descriptors", fontsize=7)
    for j, s in enumerate(samples, start=1):
        axs[0, j].imshow(s["rgb"])
        axs[0, j].scatter(s["best"][:, 0], s["best"][:, 1], c=colors, s=22, marker="x", linewidths=0.8)
        axs[0, j].scatter(s["found"][:, 0], s["found"][:, 1], facecolors="none", edgecolors=colors, s=26, linewidths=1.0)
        axs[0, j].set_title(f"test {s['variation']}: median {np.median(s['err']):.1f} cm", fontsize=7)
        axs[1, j].imshow(s["desc"])
        axs[1, j].set_title("descriptors (object bright)", fontsize=7)
    for ax in axs.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [plt.Line2D([], [], marker="o", ls="", color=c, label=nm) for c, nm in zip(colors, ref.names)]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(ref.names), 5), fontsize=6, frameon=False)
    fig.suptitle(f"{label}: circles = found, crosses = best possible pixel", fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: settings that change what a group's numbers mean: --update merges only into a file measured with the same ones
SAME_SETTINGS = ("seeds", "variations", "split", "first_variation", "checkpoint_dir", "reference_root", "checkpoint", "reference", "topk",
                 "mask", "surface_offset", "axes")


def main(args: Args) -> dict:
    torch.set_num_threads(args.threads)
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    old = json.loads(args.out.read_text()) if args.update and args.out.exists() else None
    if old is not None:
        before = old.get("settings", {})
        differ = {k: (before[k], settings[k]) for k in SAME_SETTINGS if k in before and before[k] != settings[k]}
        if differ:
            raise SystemExit(f"--update: {args.out} was measured with other settings {differ} (old, now); write another --out")
    for label in args.groups:
        if label not in GROUPS:
            raise SystemExit(f"unknown group {label!r}; allowed {list(GROUPS)}")
    if (args.checkpoint or args.reference) and len({GROUPS[g][0] for g in args.groups}) > 1:
        raise SystemExit(f"--checkpoint / --reference: one family's model and reference, but --groups {list(args.groups)} "
                         f"span the families {sorted({GROUPS[g][0] for g in args.groups})}")
    results = {}
    for label in args.groups:
        t0 = time.time()
        r, samples, provider = bench_group(label, args)
        r["wall_s"] = round(time.time() - t0, 1)
        results[label] = r
        ax = r["axes"]
        print(f"{label:28s} within_1cm {r['within_1cm']:.3f}  within_2cm {r['within_2cm']:.3f}  within_5cm {r['within_5cm']:.3f}  "
              f"median {r['median_cm']:.2f} cm  {r['ms_per_image']:.1f} ms/img  (oracle within_2cm {r['oracle']['within_2cm']:.3f}; "
              f"axes err mean deg " + ", ".join(f"{m} {a['mean_deg']:.1f}" for m, a in ax.items()) + ")")
        for name, kp in r["per_keypoint"].items():
            print(f"    {name:18s} within_2cm {kp['within_2cm']:.3f}  median {kp['median_cm']:.2f} cm   oracle median {r['oracle_per_keypoint'][name]['median_cm']:.2f} cm")
        if args.figures:
            figure(label, provider, samples, args.figure_dir / f"{label.replace('/', '_').replace('TAC-', '')}{args.figure_suffix}.png")
    for r in results.values():
        r["measured_with"] = {"groups": settings["groups"], "date": time.strftime("%Y-%m-%d")}
    if old is not None:
        results = {**old.get("results", {}), **results}
        settings["groups"] = list(results)
    doc = {"settings": settings, "torch_threads": torch.get_num_threads(), "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return doc


if __name__ == "__main__":
    main(tyro.cli(Args))
