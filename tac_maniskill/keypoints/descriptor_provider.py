"""Keypoint provider from dense descriptors (paper V-A): the TAC wrapper's ``keypoints=``.

For each reference pixel p_r of the family's reference image, the keypoint in a new image is
``p = argmin_p ‖φ(p_r) − φ(p)‖`` over the image's pixels (by default only the pixels of the
object part the keypoint is on, from the segmentation, with a valid depth), lifted to a world
point with that pixel's depth and the camera intrinsics / extrinsics, plus (by default) the
reference's small annotated offset from that surface point to the semantic point. The
descriptor distance at the match is returned as the confidence (smaller is better).

    from tac_maniskill.keypoints import DescriptorKeypoints
    provider = DescriptorKeypoints()                       # family, checkpoint, reference from the env
    env = TACWrapper(gym.make("TAC-DoorOpen-v1"), keypoints=provider)   # or: points = provider(env.unwrapped, obs)

It follows ``tac_maniskill.keypoints.provider``: ``provider(env, obs) -> (num_envs, K, 3)`` in the
env's ``keypoint_names`` order, ``refresh = "reset"`` (one image per episode), and
``object_axes(env, obs)`` (ground truth by default; ``axes="estimate"`` estimates them from the
segmented point cloud, see ``tac_maniskill.keypoints.axes``). It reads the camera from ``obs``
when that is a raw ManiSkill observation holding the camera's RGB, depth, segmentation and
parameters, and renders the camera itself otherwise (e.g. ``obs_mode="state"``).

Bad input is an error, never a silent wrong keypoint: a checkpoint of another family or shape
(``DescriptorCheckpointError``), a reference with out-of-image pixels or other names than the
env's (``ReferenceError``); an image without object pixels (or without valid depth at the match)
gives ``KeypointNotFoundError`` (``on_invalid="raise"``, the default) or NaN points flagged in
``last.valid`` (``on_invalid="nan"``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from tac_maniskill.keypoints.capture import FAMILIES, family_of_env, object_link_ids, object_mask, render_camera
from tac_maniskill.keypoints.descriptor_net import DescriptorNet, load_checkpoint
from tac_maniskill.keypoints.geometry import DEFAULT_MAX_DEPTH, depth_to_metres, lift_pixels
from tac_maniskill.keypoints.provider import KeypointNotFoundError
from tac_maniskill.keypoints.reference import Reference, ReferenceError, load_reference, load_reference_views

MASK_MODES = ("object", "keypoint_link", "none")

__all__ = ["MASK_MODES", "KeypointNotFoundError", "KeypointResult", "DescriptorKeypoints", "default_checkpoint"]


@dataclass
class KeypointResult:
    points: torch.Tensor  #: (B, K, 3) world, m (NaN where not valid)
    pixels: torch.Tensor  #: (B, K, 2) long [u, v] (-1 where not valid)
    distance: torch.Tensor  #: (B, K) descriptor distance at the match (inf where not valid)
    valid: torch.Tensor  #: (B, K) bool
    reason: list[str] = field(default_factory=list)  #: per env: "" or why it is not valid
    view: torch.Tensor | None = None  #: (B,) long: the reference view each image was matched against ("nearest"; None: "mean")
    timing_ms: dict[str, float] = field(default_factory=dict)  #: render / network / match


def default_checkpoint(family: str) -> Path:
    from tac_maniskill.assets.variations import assets_dir

    return assets_dir() / "descriptors" / f"{family}.pt"


class DescriptorKeypoints:
    """Dense-descriptor keypoint provider (see the module docstring).

    Args:
        family: "button" | "block" | "door"; None: from the env at the first call.
        checkpoint: descriptor model; default ``assets/descriptors/<family>.pt``.
        reference: a ``Reference``, a folder or a JSON path, or a list of these; default
            ``assets/<family>/``. With several references (a list, or a reference's
            ``more_views``), each keypoint's reference descriptor (and surface offset) is the
            mean over them, or, with ``views_combine="nearest"``, each image is matched against
            the one reference whose part looks most like the image's (``reference`` module).
        views: also load the ``more_views`` that a reference folder names (False: only the
            first reference of each folder).
        views_combine: "mean" or "nearest" (``reference.VIEWS_COMBINE``); None: the first
            reference's ``views_combine`` (its JSON's, default "mean"). "nearest" needs every
            reference's ``part_mask`` and ``mask="keypoint_link"``.
        camera: the env camera to read / render.
        mask: where the argmin may land: "keypoint_link" (the default: only the pixels of the
            link each keypoint belongs to, e.g. the door handle or the button cap, by the
            segmentation and the generator's keypoint definition), "object" (any of the object's
            pixels: the segmentation of ``mask_links``, default all the object's links), or
            "none" (any pixel).
        topk: 1 = the argmin (paper); k > 1 averages the 3D points of the k best pixels,
            weighted by exp(−distance / temperature).
        max_distance: matches with a larger descriptor distance are flagged not valid (None: off).
        on_invalid: "raise" (``KeypointNotFoundError``) or "nan" (NaN points, see ``last``).
        axes: "state" (the env's object axes) or "estimate" (from the segmented point cloud).
        axes_method: the estimator for ``axes="estimate"`` (``axes.AXES_METHODS``); None: the
            family's (``FamilySpec.axes_method``: door "gravity_pca", others "gravity_minrect").
        surface_offset: add each reference keypoint's annotated offset from the surface point
            at its pixel to the semantic point (``surface_offset_object`` in the reference JSON,
            object frame, 0.1-1.3 cm), rotated by this provider's object axes (``axes``). On by
            default; it matters for points inside or behind a part (the door handle's axis and
            root), whose nearest visible surface is ~1 cm away.

    The paper's setting (argmin over the object, the pixel's depth point as the keypoint) is
    ``DescriptorKeypoints(mask="object", surface_offset=False)``; the defaults are the setting
    measured best on the test variations (``baselines/bench_keypoints.py``,
    ``results/keypoints/``). With ``axes="estimate"`` nothing comes from the object state.
    """

    refresh = "reset"

    def __init__(
        self,
        family: str | None = None,
        checkpoint: str | Path | None = None,
        reference: Reference | str | Path | None = None,
        camera: str = "base_camera",
        mask: str = "keypoint_link",
        mask_links: tuple[str, ...] | None = None,
        topk: int = 1,
        temperature: float = 0.05,
        max_distance: float | None = None,
        on_invalid: str = "raise",
        axes: str = "state",
        axes_method: str | None = None,
        surface_offset: bool = True,
        views: bool = True,
        views_combine: str | None = None,
        threads: int | None = None,
    ):
        if family is not None and family not in FAMILIES:
            raise ValueError(f"unknown family {family!r}; allowed {sorted(FAMILIES)}")
        if on_invalid not in ("raise", "nan"):
            raise ValueError(f"on_invalid must be 'raise' or 'nan', got {on_invalid!r}")
        if axes not in ("state", "estimate"):
            raise ValueError(f"axes must be 'state' or 'estimate', got {axes!r}")
        if topk < 1:
            raise ValueError(f"topk must be >= 1, got {topk}")
        from tac_maniskill.keypoints.reference import VIEWS_COMBINE

        if views_combine is not None and views_combine not in VIEWS_COMBINE:
            raise ValueError(f"views_combine must be None or one of {VIEWS_COMBINE}, got {views_combine!r}")
        self._views_combine_arg = views_combine
        self.views_combine = views_combine  #: resolved at loading (None: the first reference's)
        from tac_maniskill.keypoints.axes import AXES_METHODS

        if axes_method is not None and axes_method not in AXES_METHODS:
            raise ValueError(f"axes_method must be None or one of {AXES_METHODS}, got {axes_method!r}")
        self.family = family
        self.checkpoint = checkpoint
        self.camera = camera
        if mask not in MASK_MODES:
            raise ValueError(f"mask must be one of {MASK_MODES}, got {mask!r}")
        self.mask = mask
        self.mask_links = mask_links
        self.topk = int(topk)
        self.temperature = float(temperature)
        self.max_distance = max_distance
        self.on_invalid = on_invalid
        self.axes = axes
        self.axes_method = axes_method
        self.threads = threads
        self.surface_offset = surface_offset
        self.views = views
        self._reference_arg = reference
        self.net: DescriptorNet | None = None
        self.reference: Reference | None = None  #: the first reference (figures, axes)
        self.references: list[Reference] = []  #: every reference the descriptors are averaged over
        self.reference_descriptors: torch.Tensor | None = None
        self.surface_offsets: torch.Tensor | None = None
        self.last: KeypointResult | None = None
        self.last_images: dict[str, torch.Tensor] | None = None
        if family is not None:
            self._load(family)

    # ------------------------------------------------------------------ loading
    def _load(self, family: str) -> None:
        ckpt = Path(self.checkpoint) if self.checkpoint is not None else default_checkpoint(family)
        self.net, self.checkpoint_info = load_checkpoint(ckpt, family=family)
        refs = self._references(family)
        self.references, self.reference, self.family = refs, refs[0], family
        self.views_combine = self._views_combine_arg or refs[0].views_combine
        if self.views_combine == "nearest":
            if self.mask != "keypoint_link":
                raise ValueError(f'views_combine="nearest" compares the pixels of the keypoints\' parts: it needs mask="keypoint_link", not {self.mask!r}')
            missing = [str(r.folder) for r in refs if r.part_mask is None]
            if missing:
                raise ReferenceError(f'views_combine="nearest" needs a part_mask in every reference; none in {missing} '
                                     "(annotate them again with baselines/annotate_reference.py)")
        descs, offsets, self.view_parts = [], [], []
        for ref in refs:
            with torch.inference_mode():
                desc = self.net(torch.from_numpy(ref.image)[None])[0]
            px = torch.as_tensor(ref.pixels, dtype=torch.long)
            descs.append(desc[:, px[:, 1], px[:, 0]].T)  # (K, D)
            if self.views_combine == "nearest":
                self.view_parts.append(desc[:, torch.from_numpy(ref.part_mask)].T)  # (P, D)
            if ref is refs[0]:
                self.reference_descriptor_image = desc
            offs = [e.get("surface_offset_object") if isinstance(e, dict) else None for e in (ref.extra or [])]
            if self.surface_offset and (len(offs) != len(ref.names) or any(o is None for o in offs)):
                raise ReferenceError("surface_offset=True needs a surface_offset_object for every reference keypoint (projected annotation)")
            offsets.append(offs)
        self.view_descriptors = torch.stack(descs).contiguous()  # (R, K, D)
        self.reference_descriptors = self.view_descriptors.mean(0).contiguous()  # (K, D)
        self.view_offsets = torch.tensor(offsets, dtype=torch.float32) if self.surface_offset else None  # (R, K, 3)
        self.surface_offsets = self.view_offsets.mean(0) if self.surface_offset else None

    def _references(self, family: str) -> list[Reference]:
        arg = self._reference_arg
        items = list(arg) if isinstance(arg, (list, tuple)) else [arg]
        if not items:
            raise ReferenceError("reference= is an empty list; give at least one reference")
        refs: list[Reference] = []
        for item in items:
            if isinstance(item, Reference):
                refs.append(item)
                continue
            where = family if item is None else Path(item)
            refs.extend(load_reference_views(where, family=family) if self.views else [load_reference(where, family=family)])
        for ref in refs:
            if ref.family != family:
                raise ReferenceError(f"the reference annotates the {ref.family!r} family, not {family!r}")
            if ref.names != refs[0].names:
                raise ReferenceError(f"references disagree on the keypoint names: {ref.names} vs {refs[0].names}")
        return refs

    def _ensure_loaded(self, env) -> None:
        fam = family_of_env(env)
        if self.net is None:
            self._load(fam)
        elif fam != self.family:
            raise ValueError(f"this provider is for the {self.family!r} family but the env is a {fam!r} task")
        names = list(env.keypoint_names)
        if names != list(self.reference.names):
            raise ReferenceError(f"the reference names {self.reference.names} are not the env's keypoint_names {names} (same order needed)")

    @property
    def names(self) -> list[str]:
        return list(self.reference.names) if self.reference is not None else []

    # ------------------------------------------------------------------ camera input
    def _camera_from_obs(self, env, obs) -> dict[str, torch.Tensor] | None:
        if not isinstance(obs, dict):
            return None
        data = obs.get("sensor_data", {}).get(self.camera) if isinstance(obs.get("sensor_data"), dict) else None
        params = obs.get("sensor_param", {}).get(self.camera) if isinstance(obs.get("sensor_param"), dict) else None
        if not data or not params or "rgb" not in data or "depth" not in data:
            return None
        if self.mask != "none" and "segmentation" not in data:
            return None
        out = {
            "rgb": data["rgb"][..., :3],
            "depth": depth_to_metres(data["depth"]),
            "K": params["intrinsic_cv"].float(),
            "E": params["extrinsic_cv"].float(),
        }
        if "segmentation" in data:
            seg = data["segmentation"][..., 0].long() if data["segmentation"].dim() == 4 else data["segmentation"].long()
            out["segmentation"] = seg
            out["mask"] = object_mask(seg, object_link_ids(env, self.mask_links))
        return out

    def images(self, env, obs=None) -> tuple[dict[str, torch.Tensor], float]:
        """The camera's images for ``env`` (from ``obs`` or rendered) and the render time (ms)."""
        t = time.perf_counter()
        cam = self._camera_from_obs(env, obs)
        if cam is None:
            cam = render_camera(env, self.camera, links=self.mask_links)
            return cam, (time.perf_counter() - t) * 1000
        return cam, 0.0

    # ------------------------------------------------------------------ inference
    @torch.inference_mode()
    def find(self, rgb: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, E: torch.Tensor, mask: torch.Tensor | None = None) -> KeypointResult:
        """Keypoints in images: ``rgb`` (B, H, W, 3) uint8, ``depth`` (B, H, W) m, ``K``
        (B, 3, 3), ``E`` (B, 3, 4), ``mask`` (B, H, W) or per keypoint (B, K, H, W) bool, or
        None (all pixels)."""
        if self.net is None:
            raise RuntimeError("no model loaded: pass family= or call the provider with an env first")
        prev_threads = None
        if self.threads is not None:
            prev_threads = torch.get_num_threads()
            torch.set_num_threads(self.threads)
        try:
            return self._find(rgb, depth, K, E, mask)
        finally:
            if prev_threads is not None:
                torch.set_num_threads(prev_threads)

    def _find(self, rgb, depth, K, E, mask) -> KeypointResult:
        if rgb.dim() == 3:
            rgb, depth, K, E = rgb[None], depth[None], K[None], E[None]
            mask = None if mask is None else mask[None]
        b, h, w = depth.shape
        if rgb.shape[:3] != (b, h, w) or rgb.shape[-1] != 3:
            raise ValueError(f"rgb {tuple(rgb.shape)} does not match depth {tuple(depth.shape)}")
        t0 = time.perf_counter()
        desc = self.net(rgb.cpu())  # (B, D, H, W)
        t1 = time.perf_counter()
        nearest = self.views_combine == "nearest" and len(self.view_descriptors) > 1
        if nearest and mask is None:
            raise ValueError('views_combine="nearest" needs the mask of the keypoints\' parts to compare with each view\'s part_mask')
        n_k = self.view_descriptors.shape[1]
        chosen = torch.zeros(b, dtype=torch.long)
        points = torch.full((b, n_k, 3), float("nan"))
        pixels = torch.full((b, n_k, 2), -1, dtype=torch.long)
        dist = torch.full((b, n_k), float("inf"))
        valid = torch.zeros(b, n_k, dtype=torch.bool)
        reasons = []
        for i in range(b):
            d_i = depth[i].cpu().float()
            cand = (d_i > 0) & (d_i < DEFAULT_MAX_DEPTH) & torch.isfinite(d_i)
            m_i = None if mask is None else mask[i].cpu().bool()
            if m_i is not None:
                cand &= m_i if m_i.dim() == 2 else m_i.any(0)
            rows, cols = torch.nonzero(cand, as_tuple=True)
            if len(rows) == 0:
                reasons.append("no object pixels with valid depth in the image" if mask is not None else "no valid depth in the image")
                continue
            cd = desc[i][:, rows, cols].T  # (N, D)
            if nearest:
                chosen[i] = self._nearest_view(cd)
            ref = self.view_descriptors[chosen[i]] if nearest else self.reference_descriptors
            dd = torch.cdist(ref, cd)  # (K, N)
            if m_i is not None and m_i.dim() == 3:  # per-keypoint masks (K, H, W)
                dd = dd.masked_fill(~m_i[:, rows, cols], float("inf"))
            k = min(self.topk, len(rows))
            best_d, best_i = dd.topk(k, dim=1, largest=False)
            pix = torch.stack([cols[best_i[:, 0]], rows[best_i[:, 0]]], dim=1)
            if k == 1:
                pts = lift_pixels(pix, d_i, K[i].cpu(), E[i].cpu())
            else:
                allpix = torch.stack([cols[best_i], rows[best_i]], dim=-1).reshape(-1, 2)
                allpts = lift_pixels(allpix, d_i, K[i].cpu(), E[i].cpu()).reshape(n_k, k, 3)
                wts = torch.softmax(-(best_d - best_d[:, :1]) / self.temperature, dim=1).nan_to_num(0.0)
                pts = (allpts * wts[..., None]).sum(1)
            ok = torch.isfinite(pts).all(1) & torch.isfinite(best_d[:, 0])
            if self.max_distance is not None:
                ok &= best_d[:, 0] <= self.max_distance
            points[i], pixels[i], dist[i], valid[i] = pts, torch.where(ok[:, None], pix, torch.full_like(pix, -1)), best_d[:, 0], ok
            if not ok.all():
                bad = [self.names[j] if self.names else str(j) for j in torch.nonzero(~ok).flatten().tolist()]
                reasons.append(f"no pixel (of its part, with depth) or no confident match for {bad}"
                               + (f" (max_distance {self.max_distance})" if self.max_distance is not None else ""))
            else:
                reasons.append("")
        points = torch.where(valid[..., None], points, torch.full_like(points, float("nan")))
        t2 = time.perf_counter()
        self.last_descriptors = desc
        return KeypointResult(points, pixels, dist, valid, reasons, chosen if nearest else None,
                              {"network": (t1 - t0) * 1000 / b, "match": (t2 - t1) * 1000 / b})

    def _nearest_view(self, part: torch.Tensor) -> int:
        """The reference view whose part descriptors (``part_mask``) are nearest to ``part``
        (N, D), the image's candidate pixels: the symmetric chamfer distance, mean nearest
        distance each way."""
        scores = []
        for view in self.view_parts:
            d = torch.cdist(view, part)
            scores.append(d.min(1).values.mean() + d.min(0).values.mean())
        return int(torch.stack(scores).argmin())

    def _masks(self, env, cam) -> torch.Tensor | None:
        if self.mask == "none":
            return None
        if self.mask == "object":
            return cam["mask"]
        link_of = {}
        for link, (ks, _) in env._keypoint_groups.items():
            for k in ks:
                link_of[k] = link
        seg = cam["segmentation"]
        return torch.stack([object_mask(seg, object_link_ids(env, [link_of[k]])) for k in range(len(self.names))], dim=1)  # (B, K, H, W)

    def __call__(self, env: Any, obs: Any = None) -> torch.Tensor:
        """(num_envs, K, 3) world keypoints (m) in ``env.keypoint_names`` order."""
        env = getattr(env, "unwrapped", env)
        self._ensure_loaded(env)
        cam, render_ms = self.images(env, obs)
        res = self.find(cam["rgb"], cam["depth"], cam["K"], cam["E"], self._masks(env, cam))
        res.timing_ms["render"] = render_ms
        self.last, self.last_images = res, cam
        if self.surface_offsets is not None:
            axes = self.object_axes(env, obs).cpu().float()  # (B, 3, 3) columns
            offsets = self.surface_offsets[None] if res.view is None else self.view_offsets[res.view]  # (1 or B, K, 3)
            res.points = res.points + torch.einsum("bij,bkj->bki", axes, offsets.expand(len(axes), -1, -1))
        if not res.valid.all() and self.on_invalid == "raise":
            msg = "; ".join(f"env {i}: {r}" for i, r in enumerate(res.reason) if r)
            raise KeypointNotFoundError(f"descriptor keypoints ({self.family}) not found: {msg}")
        dev = getattr(env, "device", torch.device("cpu"))
        return res.points.to(dev)

    # ------------------------------------------------------------------ axes
    def object_axes(self, env: Any, obs: Any = None) -> torch.Tensor:
        """Candidate object axes (num_envs, 3, 3), columns in the world frame: the env's state
        (``axes="state"``) or estimated from the segmented point cloud (``axes="estimate"``)."""
        env = getattr(env, "unwrapped", env)
        if self.axes == "state":
            return env.object_axes()
        from tac_maniskill.keypoints.axes import estimate_axes_from_camera

        self._ensure_loaded(env)
        cam = self.images(env, obs)[0]
        ref_axes = None if self.reference.object_axes is None else torch.as_tensor(self.reference.object_axes, dtype=torch.float32)
        method = self.axes_method or FAMILIES[self.family].axes_method
        out = estimate_axes_from_camera(cam, method=method, reference_axes=ref_axes)
        return out.to(getattr(env, "device", torch.device("cpu")))

    def __repr__(self) -> str:
        return (f"DescriptorKeypoints(family={self.family!r}, topk={self.topk}, mask={self.mask!r}, axes={self.axes!r}"
                + (f", views_combine={self.views_combine!r})" if self.views_combine not in (None, "mean") else ")"))
