"""Reference images and their annotated reference pixels, stored as data.

One reference per family under ``assets/<family>/``: ``reference.png`` (the RGB image) and
``reference_pixels.json``::

    {"format": "tac_maniskill.reference_pixels.v1",
     "family": "door",
     "image": "reference.png", "image_size": [W, H],
     "pixel_convention": "...",
     "keypoints": [{"name": "handle_root", "pixel": [u, v], ...}, ...],   # in the env's keypoint_names order
     "annotation": {"mode": "projected" | "interactive", ...provenance...},
     "camera": {"K": 3x3, "E": 3x4},          # of the reference view (optional)
     "object_axes": 3x3,                      # world-frame object axes of the reference object (optional)
     "more_views": ["views/v3_s0", ...],      # more annotated references of the family (optional)
     "views_combine": "mean" | "nearest",     # how the provider uses them (optional, default "mean")
     "part_mask": "part_mask.png"}            # the pixels of the parts the keypoints lie on (optional)

``more_views`` names folders (relative to this JSON's folder) that each hold a reference of the
same family and keypoint names: further training objects / poses annotated the same way. With
``views_combine`` "mean" the descriptor provider matches against the mean of each keypoint's
descriptor over all the views (``load_reference_views``), which is less tied to one object's
look. With "nearest" it matches each image against the one view whose part looks most like the
image's part: the symmetric chamfer distance, in descriptor space, between the view's
``part_mask`` pixels and the image's pixels of the same parts (one view per shape kind, e.g. a
straight and a strongly curved lever, whose ends sit at different places); every view then
needs a ``part_mask``. The first reference stays the one drawn in figures.

A pixel is ``[u, v]`` = [column, row] (integer index; its centre is at (u + 0.5, v + 0.5) in
the intrinsics' coordinates). ``load_reference`` validates everything (format, family, pixels
inside the image, unique names) and raises ``ReferenceError`` on any problem.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tac_maniskill.keypoints.geometry import project, world_to_camera

__all__ = [
    "REFERENCE_FORMAT",
    "PIXEL_CONVENTION",
    "ReferenceError",
    "Reference",
    "reference_dir",
    "load_reference",
    "load_reference_views",
    "save_reference",
    "project_to_pixels",
]

REFERENCE_FORMAT = "tac_maniskill.reference_pixels.v1"
PIXEL_CONVENTION = "[u, v] = [column, row] integer pixel index; centre at (u + 0.5, v + 0.5) in intrinsic_cv coordinates"


VIEWS_COMBINE = ("mean", "nearest")  #: how a reference's more_views are used (module docstring)


class ReferenceError(ValueError):
    """A reference annotation that cannot be used as it is."""


@dataclass
class Reference:
    family: str
    image: np.ndarray  #: (H, W, 3) uint8
    names: list[str]
    pixels: np.ndarray  #: (K, 2) int, [u, v]
    annotation: dict[str, Any] = field(default_factory=dict)
    camera: dict[str, Any] | None = None
    object_axes: np.ndarray | None = None  #: (3, 3) columns, world
    extra: dict[str, Any] = field(default_factory=dict)  #: per-keypoint extra fields (list of dicts)
    more_views: list[str] = field(default_factory=list)  #: folders of further references, relative to this one
    views_combine: str = "mean"  #: how the provider uses more_views, one of VIEWS_COMBINE
    part_mask: np.ndarray | None = None  #: (H, W) bool: the pixels of the links the keypoints lie on
    folder: Path | None = None  #: where it was loaded from (None: built in memory)

    def __post_init__(self):
        self.pixels = np.asarray(self.pixels)
        validate(self)


def validate(ref: Reference, source: str = "reference") -> None:
    img = np.asarray(ref.image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ReferenceError(f"{source}: the reference image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    h, w = img.shape[:2]
    px = ref.pixels
    if px.ndim != 2 or px.shape[1] != 2 or len(px) != len(ref.names) or len(px) == 0:
        raise ReferenceError(f"{source}: need one [u, v] pixel per name ({len(ref.names)} names), got pixels of shape {px.shape}")
    if not np.issubdtype(px.dtype, np.integer):
        if not np.all(np.isfinite(px)) or not np.allclose(px, np.round(px)):
            raise ReferenceError(f"{source}: pixels must be integer [u, v] indices, got {px.tolist()}")
        ref.pixels = px = np.round(px).astype(np.int64)
    bad = [(n, p.tolist()) for n, p in zip(ref.names, px) if not (0 <= p[0] < w and 0 <= p[1] < h)]
    if bad:
        raise ReferenceError(f"{source}: reference pixels outside the {w}x{h} image: {bad}")
    if len(set(ref.names)) != len(ref.names):
        raise ReferenceError(f"{source}: duplicate keypoint names {ref.names}")
    if ref.views_combine not in VIEWS_COMBINE:
        raise ReferenceError(f"{source}: views_combine {ref.views_combine!r}; allowed {list(VIEWS_COMBINE)}")
    if ref.part_mask is not None:
        mask = np.asarray(ref.part_mask)
        if mask.shape != (h, w):
            raise ReferenceError(f"{source}: part mask of shape {mask.shape}, the image is {w}x{h} (need ({h}, {w}))")
        if not mask.any():
            raise ReferenceError(f"{source}: the part mask is empty")


def reference_dir(family: str) -> Path:
    from tac_maniskill.assets.variations import assets_dir

    return assets_dir() / family


def load_reference(family_or_folder: str | Path, family: str | None = None) -> Reference:
    """Load ``<folder>/reference_pixels.json`` (+ its image); a bare family name means
    ``assets/<family>/``. With ``family``, the file must be annotated for that family."""
    folder = Path(family_or_folder)
    if not folder.exists() and isinstance(family_or_folder, str) and "/" not in family_or_folder:
        folder = reference_dir(family_or_folder)
        family = family or family_or_folder
    path = folder / "reference_pixels.json" if folder.is_dir() else folder
    if not path.is_file():
        raise FileNotFoundError(f"no reference annotation at {path}; run baselines/annotate_reference.py")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ReferenceError(f"{path} is not valid JSON: {exc}") from exc
    if doc.get("format") != REFERENCE_FORMAT:
        raise ReferenceError(f"{path}: format {doc.get('format')!r}, expected {REFERENCE_FORMAT!r}")
    if family is not None and doc.get("family") != family:
        raise ReferenceError(f"{path} annotates the {doc.get('family')!r} family, not {family!r}")
    import imageio.v2 as imageio

    img_path = path.parent / doc.get("image", "reference.png")
    if not img_path.is_file():
        raise FileNotFoundError(f"{path}: its image {img_path} is missing")
    img = np.asarray(imageio.imread(img_path))
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    size = doc.get("image_size")
    if size is not None and [img.shape[1], img.shape[0]] != list(size):
        raise ReferenceError(f"{path}: image_size {size} but {img_path.name} is {img.shape[1]}x{img.shape[0]}")
    kps = doc.get("keypoints")
    if not isinstance(kps, list) or not all(isinstance(k, dict) and "name" in k and "pixel" in k for k in kps):
        raise ReferenceError(f"{path}: 'keypoints' must be a list of {{'name', 'pixel'}} entries")
    try:
        pixels = np.asarray([k["pixel"] for k in kps], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ReferenceError(f"{path}: unreadable pixels: {exc}") from exc
    ref = Reference.__new__(Reference)
    ref.family, ref.image, ref.names, ref.pixels = doc.get("family"), img.astype(np.uint8), [k["name"] for k in kps], pixels
    ref.annotation, ref.camera = doc.get("annotation", {}), doc.get("camera")
    ref.object_axes = np.asarray(doc["object_axes"], dtype=np.float64) if doc.get("object_axes") is not None else None
    ref.extra = [{k: v for k, v in kp.items() if k not in ("name", "pixel")} for kp in kps]
    views = doc.get("more_views") or []
    if not isinstance(views, list) or not all(isinstance(v, str) and v for v in views):
        raise ReferenceError(f"{path}: 'more_views' must be a list of folder names, got {views!r}")
    ref.more_views = list(views)
    ref.views_combine = doc.get("views_combine", "mean")
    ref.part_mask = None
    if doc.get("part_mask") is not None:
        mask_path = path.parent / doc["part_mask"]
        if not mask_path.is_file():
            raise FileNotFoundError(f"{path}: its part mask {mask_path} is missing")
        mask = np.asarray(imageio.imread(mask_path))
        ref.part_mask = (mask[..., 0] if mask.ndim == 3 else mask) > 0
    ref.folder = path.parent
    validate(ref, str(path))
    return ref


def load_reference_views(family_or_folder: str | Path, family: str | None = None) -> list[Reference]:
    """The reference at ``family_or_folder`` (as ``load_reference``) followed by the references
    its ``more_views`` name. Every view must annotate the same family and the same keypoint
    names in the same order (``ReferenceError`` otherwise; a missing view folder is a
    ``FileNotFoundError``)."""
    first = load_reference(family_or_folder, family=family)
    refs = [first]
    for view in first.more_views:
        folder = first.folder / view
        if not (folder / "reference_pixels.json").is_file():
            raise FileNotFoundError(f"{first.folder / 'reference_pixels.json'} names the view {view!r}, but {folder} holds no reference_pixels.json")
        ref = load_reference(folder, family=first.family)
        if ref.names != first.names:
            raise ReferenceError(f"the view {folder} annotates {ref.names}, not the first reference's {first.names} (same names, same order needed)")
        if ref.more_views:
            raise ReferenceError(f"the view {folder} names more views itself ({ref.more_views}); list every view in the first reference")
        refs.append(ref)
    return refs


def save_reference(ref: Reference, folder: Path) -> Path:
    import imageio.v2 as imageio

    validate(ref)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(folder / "reference.png", ref.image)
    extra = ref.extra if isinstance(ref.extra, list) else [{} for _ in ref.names]
    doc = {
        "format": REFERENCE_FORMAT,
        "family": ref.family,
        "image": "reference.png",
        "image_size": [int(ref.image.shape[1]), int(ref.image.shape[0])],
        "pixel_convention": PIXEL_CONVENTION,
        "keypoints": [{"name": n, "pixel": [int(p[0]), int(p[1])], **e} for n, p, e in zip(ref.names, ref.pixels, extra)],
        "annotation": ref.annotation,
        "camera": ref.camera,
        "object_axes": None if ref.object_axes is None else np.asarray(ref.object_axes).round(6).tolist(),
    }
    if ref.more_views:
        doc["more_views"] = list(ref.more_views)
    # written only when set, so reference files made before these fields stay byte-identical
    if ref.views_combine != "mean":
        doc["views_combine"] = ref.views_combine
    if ref.part_mask is not None:
        imageio.imwrite(folder / "part_mask.png", (np.asarray(ref.part_mask, dtype=bool) * 255).astype(np.uint8))
        doc["part_mask"] = "part_mask.png"
    path = folder / "reference_pixels.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def project_to_pixels(points, K, E, depth=None, tolerance: float = 0.01):
    """World points (K, 3) -> (pixels (K, 2) int [u, v], camera depth z (K,), in_image (K,),
    visible (K,): the rendered ``depth`` (H, W) m at the pixel agrees with z within
    ``tolerance``; equal to in_image without ``depth``)."""
    cam = world_to_camera(torch.as_tensor(np.asarray(points), dtype=torch.float32), torch.as_tensor(np.asarray(E), dtype=torch.float32))
    uv, z = project(cam, torch.as_tensor(np.asarray(K), dtype=torch.float32))
    pix = torch.floor(uv).long().numpy()
    z = z.numpy()
    if depth is None:
        in_image = z > 0
        return pix, z, in_image, in_image
    h, w = np.asarray(depth).shape
    in_image = (z > 0) & (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h)
    d = np.asarray(depth)
    seen = np.where(in_image, d[pix[:, 1].clip(0, h - 1), pix[:, 0].clip(0, w - 1)], np.nan)
    visible = in_image & (np.abs(seen - z) <= tolerance)
    return pix, z, in_image, visible
