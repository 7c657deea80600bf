"""Keypoints sampled from ψθ (:class:`KeypointNet`): the keypoint provider REINFORCE trains.

At each reset the provider renders the task's policy camera (128×128 RGB, depth, segmentation),
runs ψθ, picks one 32×32 cell per keypoint — sampled from the softmax (``mode="sample"``,
training) or its most likely cell (``mode="greedy"``, evaluation) — and lifts the cell to the
mean 3D point of its object pixels (:func:`superpixel_points`); the "object" is the link the
keypoint belongs on (:data:`KEYPOINT_LINKS`: the door's handle, not the door leaf around it;
every object link elsewhere). A cell without object pixels
gives the mean point of whatever the cell sees (table, wall), flagged in ``last.on_object``:
choosing off the object then sends the policy to a wrong target, which is the signal REINFORCE
learns from (falling back to the object's centroid instead would hide the mistake). It plugs into
``TACWrapper(keypoints=...)`` like any provider (``refresh = "reset"``).

It keeps what REINFORCE needs: the images it saw and the cells it chose (``last``), so the
trainer can recompute ``log πθ(cell | image)`` with gradients in one batch after the episodes
(the rollouts themselves run without autograd).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from tac_maniskill.keypoints.capture import render_camera
from tac_maniskill.keypoints.geometry import DEFAULT_MAX_DEPTH, backproject, camera_to_world, pixel_centres
from tac_maniskill.reinforce.keypoint_net import GRID, KeypointNet, superpixel_points

MODES = ("sample", "greedy")

#: The object links a task's keypoint lies on (object pixels for targets and ``object_cells``);
#: tasks not listed use all their object links.
KEYPOINT_LINKS = {"door_open": ("handle",)}

__all__ = ["MODES", "KEYPOINT_LINKS", "KeypointSample", "LearnedKeypoints", "image_to_input", "masked_logits", "object_cells_of",
           "points_in_object_frame", "world_points_image"]


@dataclass
class KeypointSample:
    rgb: torch.Tensor  #: (B, 128, 128, 3) uint8, the image ψθ saw
    cells: torch.Tensor  #: (B, K) long, chosen flat cell indices in [0, 1024)
    points: torch.Tensor  #: (B, K, 3) world, m
    on_object: torch.Tensor  #: (B, K) bool: the cell held object pixels
    mask: torch.Tensor  #: (B, 128, 128) bool object pixels
    allowed: torch.Tensor | None = None  #: (B, 1024) bool cells the choice was restricted to (None: all)
    #: (B, K, 3) the points in the object's frame when they were chosen (m; the env's
    #: ``object_pose_matrix``: the door's handle, the block, the button's box), None for an env without one
    points_object: torch.Tensor | None = None
    K: torch.Tensor | None = None  #: (B, 3, 3) the camera's intrinsics (OpenCV)
    E: torch.Tensor | None = None  #: (B, 3, 4) the camera's extrinsics, world → camera (OpenCV)
    #: (B, K, 3) world, m: the ground-truth semantic keypoints of the provider's ``truth`` names at
    #: the moment of the choice (evaluation only), None without them
    truth: torch.Tensor | None = None


def image_to_input(rgb: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) uint8 → (B, 3, H, W) float in [0, 1], ψθ's input."""
    return rgb.permute(0, 3, 1, 2).float() / 255.0


def object_cells_of(object_pixels: torch.Tensor) -> torch.Tensor:
    """(B, 128, 128) bool object pixels → (B, 1024) bool: the 4×4 cells holding at least one."""
    b = object_pixels.shape[0]
    return object_pixels.reshape(b, GRID, 4, GRID, 4).any(4).any(2).reshape(b, GRID * GRID)


def masked_logits(logits: torch.Tensor, allowed: torch.Tensor | None) -> torch.Tensor:
    """(B, K, 32, 32) logits flattened to (B, K, 1024), −inf outside ``allowed`` (B, 1024) cells
    (an image with no allowed cell keeps all of them)."""
    flat = logits.flatten(2)
    if allowed is None:
        return flat
    allowed = allowed | ~allowed.any(-1, keepdim=True)
    return flat.masked_fill(~allowed[:, None, :], float("-inf"))


def world_points_image(depth: torch.Tensor, K: torch.Tensor, E: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Every pixel of (B, H, W) depth images (m) lifted to world points (B, H, W, 3), and the
    (B, H, W) mask of pixels with a valid depth."""
    b, h, w = depth.shape
    v, u = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    uv = pixel_centres(torch.stack([u.reshape(-1), v.reshape(-1)], dim=1))
    out = torch.empty(b, h * w, 3)
    for i in range(b):
        out[i] = camera_to_world(backproject(uv, depth[i].reshape(-1), K[i]), E[i])
    valid = (depth > 0) & (depth < DEFAULT_MAX_DEPTH) & torch.isfinite(depth)
    return out.reshape(b, h, w, 3), valid


def points_in_object_frame(env, points: torch.Tensor) -> torch.Tensor | None:
    """World points (B, K, 3) in the env's object frame (``object_pose_matrix``), or None
    when the env has no such frame."""
    if not hasattr(env, "object_pose_matrix"):
        return None
    mat = env.object_pose_matrix().cpu().to(points.dtype)
    return (points - mat[:, None, :3, 3]) @ mat[:, :3, :3]


class LearnedKeypoints:
    """Provider ``(env, obs) -> (num_envs, K, 3)`` from ψθ (see the module docstring).

    Args:
        net: the keypoint network (its ``num_keypoints`` outputs are the provider's keypoints).
        mode: "sample" (from the softmax; training) or "greedy" (the most likely cell).
        camera: the env camera to render.
        generator: torch generator for the sampling (reproducible rollouts).
        object_cells: restrict the softmax to cells that hold object pixels (segmentation), so
            that every choice lands on the object; off (the paper's softmax over all 32×32
            cells) by default.
        truth: names of the env's semantic keypoints, one per output, that each choice is
            compared with (recorded in ``last.truth``; for evaluation, never seen by ψθ).
    """

    refresh = "reset"

    def __init__(self, net: KeypointNet, mode: str = "sample", camera: str = "base_camera", generator: torch.Generator | None = None,
                 object_cells: bool = False, truth: list[str] | None = None):
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: allowed {list(MODES)}")
        if truth is not None and len(truth) != net.num_keypoints:
            raise ValueError(f"truth={truth}: one semantic keypoint name per ψθ output ({net.num_keypoints})")
        self.truth = truth
        self.net = net
        self.mode = mode
        self.camera = camera
        self.generator = generator
        self.object_cells = object_cells
        self.last: KeypointSample | None = None
        #: with ``keep_graph``: the last call's masked logits (B, K, 1024), with their graph
        self.keep_graph = False
        self.last_logits: torch.Tensor | None = None
        self.seconds = 0.0  #: time spent in calls (rendering, ψθ), s; reset it to time a span

    @torch.no_grad()
    def choose(self, rgb: torch.Tensor, allowed: torch.Tensor | None = None) -> torch.Tensor:
        """Cells (B, K) for (B, 128, 128, 3) uint8 images (only ``allowed`` (B, 1024) cells if given)."""
        return self._pick(masked_logits(self.net(image_to_input(rgb)), allowed))  # (B, K, 1024) logits

    def _pick(self, logits: torch.Tensor) -> torch.Tensor:
        if self.mode == "greedy":
            return logits.argmax(-1)
        probs = logits.softmax(-1)
        b, k, n = probs.shape
        return torch.multinomial(probs.reshape(b * k, n), 1, generator=self.generator).reshape(b, k)

    def __call__(self, env, obs=None) -> torch.Tensor:
        t0 = time.perf_counter()
        cam = render_camera(env, self.camera, links=KEYPOINT_LINKS.get(getattr(env, "TASK", None)))
        rgb = cam["rgb"].cpu()
        if rgb.shape[1:3] != (GRID * 4, GRID * 4):
            raise ValueError(f"camera {self.camera!r} gives {tuple(rgb.shape[1:3])} images; ψθ needs 128×128")
        points, valid = world_points_image(cam["depth"].cpu(), cam["K"].cpu(), cam["E"].cpu())
        mask = cam["mask"].cpu()
        allowed = object_cells_of(valid & mask) if self.object_cells else None
        if self.keep_graph:  # this forward pass is also the one the REINFORCE gradient flows through
            self.last_logits = masked_logits(self.net(image_to_input(rgb)), allowed)
            cells = self._pick(self.last_logits.detach())
        else:
            cells = self.choose(rgb, allowed) if allowed is not None else self.choose(rgb)
        targets, ok = superpixel_points(points, valid & mask, cells)
        if not ok.all():
            anything, _ = superpixel_points(points, valid, cells)  # the cell's own surface, object or not
            targets = torch.where(ok[..., None], targets, anything)
        truth = None
        if self.truth is not None:
            names = list(env.keypoint_names)
            unknown = [n for n in self.truth if n not in names]
            if unknown:
                raise ValueError(f"truth={self.truth}: {unknown} not among this env's keypoints {names}")
            truth = env.semantic_keypoints().cpu()[:, [names.index(n) for n in self.truth]]
        self.last = KeypointSample(rgb=rgb, cells=cells, points=targets, on_object=ok, mask=mask, allowed=allowed,
                                   points_object=points_in_object_frame(env, targets), K=cam["K"].cpu(), E=cam["E"].cpu(),
                                   truth=truth)
        self.seconds += time.perf_counter() - t0
        return targets.to(env.device)

    def __repr__(self) -> str:
        return f"LearnedKeypoints(mode={self.mode!r}, keypoints={self.net.num_keypoints})"
