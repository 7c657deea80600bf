"""Annotate the reference image of a family: ``assets/<family>/reference.png`` +
``reference_pixels.json`` (format: ``tac_maniskill.keypoints.reference``).

The reference image is the task's policy camera (``base_camera``) on a *training* object
(train split, ``--variation``, reset ``--seed``), i.e. an image of the kind the descriptors are
trained on.

Reproducible mode (default): the generator's semantic points (``env.semantic_keypoints()``) are
projected into the image; the JSON records ``"mode": "projected"``, the env, variation and seed,
and for each point whether the surface seen at its pixel is the point itself (``visible``) or
something in front of it (``depth_gap_m``)::

    python baselines/annotate_reference.py --family door
    python baselines/annotate_reference.py --family all

Interactive mode (matplotlib): click the keypoints in the env's ``keypoint_names`` order (the
title says which is next); right click / backspace undoes, close the window to save; recorded
as ``"mode": "interactive"``::

    python baselines/annotate_reference.py --family door --interactive

More views: ``--add-view`` annotates the object (``--variation``, ``--seed``) the same way into
``<out>/views/v<variation>_s<seed>/`` and lists it in ``<out>/reference_pixels.json``'s
``more_views``; the descriptor provider then matches against each keypoint's mean descriptor over
all the views (``tac_maniskill.keypoints.reference.load_reference_views``)::

    python baselines/annotate_reference.py --family block --variation 3 --add-view

Another variation group's training object: ``--handle-family`` (door) / ``--variation-group``
(button, block), with an ``--out`` of its own (the provenance records the env kwargs)::

    python baselines/annotate_reference.py --family door --handle-family varied --out assets/door_varied
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import tyro

import tac_maniskill  # noqa: F401
from tac_maniskill.keypoints.capture import FAMILIES, group_env_kwargs, object_link_ids, object_mask, render_camera, set_robot_visible
from tac_maniskill.keypoints.reference import VIEWS_COMBINE, Reference, load_reference, project_to_pixels, reference_dir, save_reference


@dataclass
class Args:
    family: str = "all"  #: button | block | door | all
    variation: int = 0  #: train-split variation of the reference object
    seed: int = 0  #: reset seed (the object's pose)
    hide_robot: bool = False  #: hide the robot's visuals in the reference image
    interactive: bool = False
    out: Path | None = None  #: default assets/<family>/
    add_view: bool = False  #: annotate a further view of <out>'s reference (see the module docstring) instead of replacing it
    views_combine: str | None = None  #: how the provider uses the views: mean | nearest (unset: keep the reference's; see tac_maniskill.keypoints.reference)
    handle_family: str | None = None  #: door only: the variation group of the reference object (default: the family's, simple)
    variation_group: str | None = None  #: button / block only: the variation group of the reference object (default: default)


def render_reference(family: str, variation: int, seed: int, hide_robot: bool, env_kwargs: dict | None = None):
    fam = FAMILIES[family]
    env_kwargs = fam.env_kwargs if env_kwargs is None else env_kwargs
    env = gym.make(fam.env_id, obs_mode="state", split="train", variation=variation, **env_kwargs)
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        if hide_robot:
            set_robot_visible(u, False)
        cam = render_camera(u, "base_camera")
        parts = object_mask(cam["segmentation"], object_link_ids(u, list(u._keypoint_groups)))[0]  # the links the keypoints lie on
        return {
            "part_mask": parts.numpy(),
            "rgb": cam["rgb"][0].numpy().astype(np.uint8),
            "depth": cam["depth"][0].numpy(),
            "mask": cam["mask"][0].numpy(),
            "K": cam["K"][0].numpy(),
            "E": cam["E"][0].numpy(),
            "keypoints": u.semantic_keypoints()[0].numpy(),
            "names": list(u.keypoint_names),
            "object_axes": u.object_axes()[0].numpy(),
            "env_id": fam.env_id,
            "env_kwargs": env_kwargs,
        }
    finally:
        env.close()


def nearest_surface_pixels(r: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per semantic point, the object pixel (valid depth) whose world point is nearest to it,
    and that distance (m): for a visible point its own pixel, for a hidden one (inside a bar,
    behind the lever) the nearest visible object surface."""
    from tac_maniskill.keypoints.geometry import backproject, camera_to_world, pixel_centres

    depth = torch.as_tensor(r["depth"])
    ok = torch.as_tensor(r["mask"]) & (depth > 0) & (depth < 5.0)
    rows, cols = torch.nonzero(ok, as_tuple=True)
    if len(rows) == 0:
        raise SystemExit("the reference view shows no object pixels")
    pix = torch.stack([cols, rows], 1)
    world = camera_to_world(backproject(pixel_centres(pix), depth[rows, cols], r["K"]), r["E"])
    d = torch.cdist(torch.as_tensor(r["keypoints"], dtype=torch.float32), world)
    gap, idx = d.min(1)
    return pix[idx].numpy().astype(np.int64), gap.numpy(), world[idx].numpy()


def click_pixels(image: np.ndarray, names: list[str]) -> np.ndarray:
    import matplotlib.pyplot as plt

    clicks: list[tuple[int, int]] = []
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(image)
    marks = []

    def title():
        nxt = names[len(clicks)] if len(clicks) < len(names) else "done: close the window"
        ax.set_title(f"click: {nxt}   ({len(clicks)}/{len(names)}; right click undoes)")
        fig.canvas.draw_idle()

    def on_click(ev):
        if ev.inaxes is not ax:
            return
        if ev.button == 3 and clicks:
            clicks.pop()
            marks.pop().remove()
        elif ev.button == 1 and len(clicks) < len(names) and ev.xdata is not None:
            u, v = int(np.floor(ev.xdata + 0.5)), int(np.floor(ev.ydata + 0.5))  # imshow pixel centres are integers
            clicks.append((u, v))
            marks.append(ax.scatter([u], [v], c="yellow", s=30, marker="+"))
        title()

    def on_key(ev):
        if ev.key == "backspace" and clicks:
            clicks.pop()
            marks.pop().remove()
            title()

    fig.canvas.mpl_connect("button_press_event", on_click)
    fig.canvas.mpl_connect("key_press_event", on_key)
    title()
    plt.show()
    if len(clicks) != len(names):
        raise SystemExit(f"{len(clicks)} of {len(names)} keypoints clicked; nothing saved")
    return np.asarray(clicks, dtype=np.int64)


def annotate(family: str, args: Args) -> Path:
    r = render_reference(family, args.variation, args.seed, args.hide_robot, group_env_kwargs(family, args.handle_family, args.variation_group))
    pix, z, in_image, visible = project_to_pixels(r["keypoints"], r["K"], r["E"], r["depth"])
    provenance = {
        "env_id": r["env_id"], "env_kwargs": r["env_kwargs"], "split": "train", "variation": args.variation, "reset_seed": args.seed,
        "camera": "base_camera", "robot_hidden": args.hide_robot,
    }
    extra = []
    if args.interactive:
        pixels = click_pixels(r["rgb"], r["names"])
        annotation = {"mode": "interactive", **provenance}
        extra = [{"source": "clicked"} for _ in r["names"]]
    else:
        if not in_image.all():
            out = [n for n, ok in zip(r["names"], in_image) if not ok]
            raise SystemExit(f"{family}: semantic points {out} project outside the reference image; pick another --variation/--seed")
        pixels, gaps, surface = nearest_surface_pixels(r)
        offsets = (r["keypoints"] - surface) @ r["object_axes"]  # world offset -> object frame: R^T (x_sem - x_surf)
        annotation = {"mode": "projected",
                      "how": "each generator semantic point (env.semantic_keypoints()) -> the object pixel whose back-projected surface point "
                             "is nearest to it (its straight projection when that pixel shows the point itself)",
                      **provenance,
                      "command": f"python baselines/annotate_reference.py --family {family} --variation {args.variation} --seed {args.seed}"
                                 + (" --hide-robot" if args.hide_robot else "")
                                 + (f" --handle-family {args.handle_family}" if args.handle_family else "")
                                 + (f" --variation-group {args.variation_group}" if args.variation_group else "")
                                 + (f" --out {args.out}" if args.out else "")}
        for k in range(len(r["names"])):
            seen = float(r["depth"][pix[k, 1], pix[k, 0]])
            extra.append({"source": "projected", "world": [round(float(x), 5) for x in r["keypoints"][k]],
                          "projection_pixel": [int(pix[k, 0]), int(pix[k, 1])], "projection_visible": bool(visible[k]),
                          "projection_depth_gap_m": round(float(z[k] - seen), 4), "surface_gap_m": round(float(gaps[k]), 4),
                          "surface_offset_object": [round(float(x), 5) for x in offsets[k]]})
    ref = Reference(family, r["rgb"], r["names"], pixels, annotation, {"K": r["K"].round(5).tolist(), "E": r["E"].round(6).tolist()},
                    r["object_axes"], extra, part_mask=r["part_mask"])
    out = args.out or reference_dir(family)
    if args.add_view:
        first = load_reference(out, family=family)
        if first.names != ref.names:
            raise SystemExit(f"{out} annotates {first.names}, this view {ref.names}")
        view = f"views/v{args.variation}_s{args.seed}"
        if annotation["mode"] == "projected":
            annotation["command"] += " --add-view"
        path = save_reference(ref, out / view)
        changed = view not in first.more_views or (args.views_combine is not None and args.views_combine != first.views_combine)
        if view not in first.more_views:
            first.more_views.append(view)
        if args.views_combine is not None:
            first.views_combine = args.views_combine
        if changed:
            save_reference(first, out)
        print(f"{family}: view {view} added to {out / 'reference_pixels.json'} (views: {first.more_views})")
    else:
        if (out / "reference_pixels.json").is_file():  # re-annotating the first view keeps the others and how they combine
            old = load_reference(out, family=family)
            ref.more_views, ref.views_combine = old.more_views, old.views_combine
        if args.views_combine is not None:
            ref.views_combine = args.views_combine
        path = save_reference(ref, out)
    print(f"{family}: {path}  pixels {pixels.tolist()}  surface gaps (m) {[e.get('surface_gap_m') for e in extra]}")
    return path


def main(args: Args) -> None:
    torch.set_num_threads(1)
    if args.views_combine is not None and args.views_combine not in VIEWS_COMBINE:
        raise ValueError(f"--views-combine {args.views_combine!r}: allowed {list(VIEWS_COMBINE)}")
    families = list(FAMILIES) if args.family == "all" else [args.family]
    for family in families:
        annotate(family, args)


if __name__ == "__main__":
    main(tyro.cli(Args))
