"""Command line tools for the generated objects.

    python -m tac_maniskill.assets generate --task door_open [--split test] [--group complex] [--count 2] [--out DIR]
    python -m tac_maniskill.assets sample --task door_open [--family curved] [--space varied] [--count 8] [--seed 0] [--out DIR]
    python -m tac_maniskill.assets splits [--out DIR]

``generate`` exports shipped variations (default: every group of the test split), ``sample``
freshly sampled specs (``--space sizes``: the sizes the default splits vary; ``--space
varied``: also the shape fields, as the ``varied`` groups; each task and family draws from its
own stream of the seed, so two families at one seed differ). Both write one folder per object, ``DIR/<i>_<spec hash>/``, holding

- ``spec.json``: the spec (``spec_from_dict`` reads it back);
- ``mesh_<link>.obj``: each link's visual mesh in its link frame (m);
- ``keypoints.json``: keypoint name -> {"link": link name, "xyz": point in that link frame (m)};
- ``links.json``: link name -> {"origin": rest position of the link frame in the object frame
  (m), "mesh": the OBJ file, "color": RGBA, "hulls": cached coacd hull files of its meshes};

plus ``DIR/index.json`` (what each folder holds) and the contact sheet ``DIR/preview.png``.
The coacd hulls of non-convex meshes are built into the hull cache
(``$TAC_MANISKILL_CACHE``, default ``~/.cache/tac_maniskill``). ``splits`` regenerates the
variation split files (default: the ones shipped in ``assets/variations``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


from tac_maniskill import assets as A
from tac_maniskill.assets import variations as V
from tac_maniskill.assets.hulls import CacheNotWritable

#: What ``sample --family`` chooses between, per task.
TASK_FAMILIES: dict[str, tuple[str, ...]] = {
    "button_press": A.BUTTON_SHAPES,
    "block_tumble": ("cuboid",),
    "door_open": A.HANDLE_FAMILIES,
}


#: The links of each task's objects (what ``--preview-links`` chooses from).
TASK_LINKS: dict[str, tuple[str, ...]] = {
    "button_press": ("box", "button"),
    "block_tumble": ("block",),
    "door_open": ("frame", "door", "handle"),
}


class UsageError(ValueError):
    """A bad command line value; the message names it and the allowed values."""


def _check_choice(what: str, value, allowed) -> None:
    if value not in allowed:
        raise UsageError(f"unknown {what} {value!r}; allowed: {', '.join(map(str, allowed))}")


def _check_count(count: int | None) -> None:
    if count is not None and count < 1:
        raise UsageError(f"--count must be at least 1, got {count}")


def _check_preview_links(task: str, links: list[str] | None) -> None:
    for link in links or ():
        _check_choice(f"{task} --preview-links link", link, TASK_LINKS[task])


def _family(spec: A.Spec) -> str:
    if isinstance(spec, A.DoorSpec):
        return spec.handle_family
    if isinstance(spec, A.ButtonSpec):
        return spec.button_shape
    return "cuboid"


def write_object(folder: Path, spec: A.Spec, hull_root: Path | None = None) -> A.ObjectGeometry:
    """Write the spec, per-link meshes, keypoints and link layout of one object into ``folder``
    and build the coacd hulls of its mesh shapes (see the module docstring for the files)."""
    from tac_maniskill.assets.preview import link_origins

    folder.mkdir(parents=True, exist_ok=True)
    geometry = A.generate(spec)
    (folder / "spec.json").write_text(json.dumps(spec.to_dict(), indent=1) + "\n")
    origins = link_origins(spec)
    links = {}
    for name, link in geometry.links.items():
        A.link_to_trimesh(link).export(folder / f"mesh_{name}.obj")
        hulls = []
        for shape in link.shapes:
            if isinstance(shape, A.MeshShape):
                hulls += [str(p) for p in A.hull_files(shape.mesh, shape.key, root=hull_root)[1]]
        links[name] = {
            "origin": [float(v) for v in origins[name]],
            "mesh": f"mesh_{name}.obj",
            "color": list(link.color),
            "hulls": hulls,
        }
    (folder / "links.json").write_text(json.dumps(links, indent=1) + "\n")
    keypoints = {name: {"link": link, "xyz": [float(v) for v in p]} for name, (link, p) in geometry.keypoints.items()}
    (folder / "keypoints.json").write_text(json.dumps(keypoints, indent=1) + "\n")
    return geometry


def export(entries: list[tuple[A.Spec, str, dict]], out: Path, preview: bool = True, desc: str = "objects",
           preview_links: tuple[str, ...] | None = None) -> list[Path]:
    """Write every (spec, title, index record) into ``out`` with a progress bar, then
    ``index.json`` and (unless ``preview`` is off) ``preview.png``, drawing only
    ``preview_links`` when given. Returns the object folders."""
    from tqdm import tqdm

    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is an existing file, not a folder; give a new or existing folder")
    out.mkdir(parents=True, exist_ok=True)
    folders, pairs, index = [], [], []
    for i, (spec, _, record) in enumerate(tqdm(entries, desc=desc, unit="object")):
        folder = out / f"{i:03d}_{spec.spec_hash()}"
        pairs.append((spec, write_object(folder, spec)))
        folders.append(folder)
        index.append({"dir": folder.name, "hash": spec.spec_hash(), "family": _family(spec), **record})
    (out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    message = f"wrote {len(folders)} objects to {out}"
    if preview:
        from tac_maniskill.assets.preview import render_preview

        sheet = render_preview(pairs, [title for _, title, _ in entries], out / "preview.png", links=preview_links)
        message += f" (contact sheet {sheet})"
    print(message)
    return folders


def cmd_generate(args: argparse.Namespace) -> list[Path]:
    groups = V.TASK_GROUPS[args.task]
    if args.group is not None:
        _check_choice(f"{args.task} --group", args.group, groups)
        groups = (args.group,)
    _check_count(args.count)
    _check_preview_links(args.task, args.preview_links)
    several_groups = len(V.TASK_GROUPS[args.task]) > 1
    entries = []
    for group in groups:
        specs = A.load_variations(args.task, args.split, group)
        if args.count is not None and args.count > len(specs):
            raise UsageError(f"--count {args.count} is more than the {len(specs)} variations in {args.task}/{args.split}/{group}")
        for j, spec in enumerate(specs[: args.count]):
            title = _wrap(f"{group + ' ' if several_groups else ''}{args.split}[{j}] {_family(spec)} {shape_label(spec)}")
            entries.append((spec, title, {"task": args.task, "split": args.split, "group": group, "index": j}))
    out = args.out or Path("demo_output/assets") / f"{args.task}_{args.split}"
    return export(entries, out, preview=not args.no_preview, desc=f"{args.task} {args.split}", preview_links=args.preview_links)


#: What ``sample --space`` chooses between: the size-only samplers or the shape-field ones.
SAMPLE_SPACES = ("sizes", "varied")


def sample_specs(task: str, family: str | None, count: int, seed: int, space: str = "sizes") -> list[A.Spec]:
    """``count`` specs sampled from the documented ranges of ``space`` (``SAMPLE_SPACES``) with
    the generator ``variations.sample_rng(seed, "sample", task, family or "any")``: each task
    and family has its own stream, so two families at the same seed get different sizes.
    ``family`` fixes the door handle family or the button shape (None: drawn at random)."""
    _check_choice("task", task, V.TASKS)
    _check_choice("--space", space, SAMPLE_SPACES)
    if family is not None:
        _check_choice(f"{task} --family", family, TASK_FAMILIES[task])
    rng = V.sample_rng(seed, "sample", task, family or "any")
    varied = space == "varied"
    specs = []
    for _ in range(count):
        if task == "door_open":
            sample = A.sample_varied_door_spec if varied else A.sample_door_spec
            specs.append(sample(rng, family or str(rng.choice(A.HANDLE_FAMILIES))))
        elif task == "button_press":
            spec = (A.sample_varied_button_spec if varied else A.sample_button_spec)(rng)
            specs.append(dataclasses.replace(spec, button_shape=family) if family else spec)
        else:
            specs.append((A.sample_varied_block_spec if varied else A.sample_block_spec)(rng))
    return specs


def shape_label(spec: A.Spec) -> str:
    """A short description of a spec's non-default shape fields, for contact-sheet titles."""
    parts = []
    for name in type(spec).SHAPE_FIELDS:
        if not spec.is_default(name):
            value = getattr(spec, name)
            parts.append(f"{name}={value:.3g}" if isinstance(value, float) else f"{name}={value}")
    return " ".join(parts)


def cmd_sample(args: argparse.Namespace) -> list[Path]:
    _check_count(args.count)
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    _check_preview_links(args.task, args.preview_links)
    specs = sample_specs(args.task, args.family, args.count, args.seed, args.space)
    entries = [
        (spec, _wrap(f"seed {args.seed} #{i} {_family(spec)} {shape_label(spec)}"), {"task": args.task, "seed": args.seed, "space": args.space, "index": i})
        for i, spec in enumerate(specs)
    ]
    suffix = "" if args.space == "sizes" else f"_{args.space}"
    out = args.out or Path("demo_output/assets") / f"{args.task}_sample{suffix}_{args.seed}"
    return export(entries, out, preview=not args.no_preview, desc=f"{args.task} sample", preview_links=args.preview_links)


def _wrap(title: str, width: int = 36) -> str:
    """Break a contact-sheet title into lines of at most about ``width`` characters."""
    lines, line = [], ""
    for word in title.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return "\n".join(lines + [line])


def cmd_splits(args: argparse.Namespace) -> list[Path]:
    paths = V.write_splits(args.out)
    for path in paths:
        print(f"wrote {path}")
    return paths


def build_parser() -> argparse.ArgumentParser:
    first, rest = __doc__.split("\n\n", 1)
    parser = argparse.ArgumentParser(
        prog="python -m tac_maniskill.assets", description=first, epilog=rest, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="{generate,sample,splits}")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--task", required=True, choices=V.TASKS)
        p.add_argument("--out", type=Path, default=None, help="output folder (default demo_output/assets/...)")
        p.add_argument("--no-preview", action="store_true", help="skip the preview.png contact sheet")
        p.add_argument("--preview-links", nargs="+", default=None, help="draw only these links in the contact sheet (e.g. handle)")

    g = sub.add_parser("generate", help="export shipped variations (meshes, keypoints, hulls, preview)")
    common(g)
    g.add_argument("--split", default="test", choices=V.SPLITS)
    g.add_argument("--group", default=None, help="variation group (default: every group of the task)")
    g.add_argument("--count", type=int, default=None, help="first N variations of each group (default: all)")
    g.set_defaults(func=cmd_generate, parser=g)

    s = sub.add_parser("sample", help="export freshly sampled specs")
    common(s)
    families = "; ".join(f"{task}: {', '.join(f)}" for task, f in TASK_FAMILIES.items())
    s.add_argument("--family", default=None, help=f"handle family or button shape (default: drawn at random); {families}")
    s.add_argument("--count", type=int, default=8)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--space", default="sizes", choices=SAMPLE_SPACES, help="sizes only, or the shape fields too (as the varied groups)")
    s.set_defaults(func=cmd_sample, parser=s)

    p = sub.add_parser("splits", help="regenerate the train / test variation files")
    p.add_argument("--out", type=Path, default=None, help="folder for the <task>.json files (default: the shipped ones)")
    p.set_defaults(func=cmd_splits, parser=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (ValueError, CacheNotWritable) as e:  # bad values (UsageError), invalid variation files, an unwritable hull cache
        args.parser.error(str(e))
    return 0


if __name__ == "__main__":
    sys.exit(main())
