"""Multi-view RGB-D capture from the tasks' own scenes, for training dense descriptors.

For each object family (``FAMILIES``: button, block, door) and each of a few training
variations, the task env is reset a few times (the object lands at a new random pose each time:
a *scene*), and the env's own ``base_camera`` is moved to many random poses around the object
(``scene.update_render()`` + ``capture()`` per pose). Each view stores RGB, depth, the object
mask (segmentation ids of the object's links), the full segmentation, and the camera
intrinsics and extrinsics. View 0 of every scene is the policy-time pose of the task camera.

The robot stays where the task puts it at reset; in a fraction of the scenes its visuals are
hidden (CPU render only) so the object is seen unoccluded, in the rest it is visible as it is at
policy time (it is background: never in the object mask). The sampling is deterministic given
the seed.

On disk (``write_scene``): one ``scene_XXXX.npz`` per scene with ``rgb`` (V, H, W, 3) uint8,
``depth`` (V, H, W) uint16 millimetres, ``mask`` (V, H, W) bool, ``segmentation`` (V, H, W)
int16, ``K`` (V, 3, 3), ``E`` (V, 3, 4) OpenCV world->camera, ``keypoints`` (K, 3) world,
``object_axes`` (3, 3), plus ``meta.json`` for the capture as a whole.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import sapien
import torch

from tac_maniskill.tasks import REGISTRY

__all__ = [
    "FamilySpec",
    "FAMILIES",
    "family_of_env",
    "object_link_ids",
    "object_mask",
    "set_robot_visible",
    "render_camera",
    "sample_view_poses",
    "capture_family",
    "group_env_kwargs",
    "load_scene",
    "list_scenes",
]


@dataclass(frozen=True)
class FamilySpec:
    """How to capture one object family. Angles in degrees, lengths in metres.

    The camera looks at the mean of ``focus_keypoints`` (the object's semantic points, known at
    capture time) plus a jitter, from a direction within ``azimuth_range`` / ``elevation_range``
    of world azimuth / elevation, at ``distance_scale`` times the policy camera's distance."""

    name: str
    task: str  #: variation-file key
    env_id: str
    env_kwargs: dict = field(default_factory=dict)
    focus_keypoints: tuple[str, ...] | None = None  #: None: all keypoints
    azimuth_range: tuple[float, float] = (-150.0, -30.0)
    elevation_range: tuple[float, float] = (18.0, 75.0)
    distance_scale: tuple[float, float] = (0.6, 1.25)
    target_jitter: float = 0.03
    mask_links: tuple[str, ...] | None = None  #: object links in the mask (None: all)
    focus_links: tuple[str, ...] | None = None  #: small parts the keypoints are on: training oversamples their matches
    axes_method: str = "gravity_minrect"  #: default estimator of the object axes from the point cloud (``axes.AXES_METHODS``)


def _family(name: str, **kwargs) -> FamilySpec:
    """The capture settings of an object family, its task and env id from the task registry."""
    t = next(t for t in REGISTRY.values() if t.family == name)
    return FamilySpec(name, t.task, t.env_id, **kwargs)


FAMILIES: dict[str, FamilySpec] = {
    "button": _family("button", azimuth_range=(-150.0, -20.0), focus_links=("button",)),
    "block": _family("block", azimuth_range=(-150.0, -20.0)),
    "door": _family(
        "door",
        env_kwargs={"handle_family": "simple"},
        focus_keypoints=("handle_root", "handle_middle", "handle_end"),
        azimuth_range=(-170.0, -85.0),
        elevation_range=(10.0, 65.0),
        distance_scale=(0.55, 1.2),
        target_jitter=0.04,
        focus_links=("handle",),
        axes_method="gravity_pca",  # the panel's footprint is a thin line: its principal axis is exact
    ),
}
_ENV_FAMILY = {spec.env_id: name for name, spec in FAMILIES.items()}


def family_of_env(env) -> str:
    """The descriptor family of an (unwrapped) task env."""
    spec_id = getattr(getattr(env, "spec", None), "id", None)
    if spec_id in _ENV_FAMILY:
        return _ENV_FAMILY[spec_id]
    task = getattr(env, "TASK", None)
    for name, fam in FAMILIES.items():
        if fam.task == task:
            return name
    raise ValueError(f"no descriptor family for env {env!r} (known: {sorted(FAMILIES)})")


# ---------------------------------------------------------------------------------- rendering
def object_link_ids(env, links: Iterable[str] | None = None) -> torch.Tensor:
    """Segmentation ids (num_envs, L) of the object's links (``env._object_links``)."""
    objs = env._object_links
    names = list(objs) if links is None else list(links)
    unknown = [n for n in names if n not in objs]
    if unknown:
        raise ValueError(f"unknown object links {unknown}; the env has {list(objs)}")
    return torch.stack([objs[n].per_scene_id.reshape(-1).long() for n in names], dim=1)


def object_mask(segmentation: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
    """Object mask (B, H, W) bool from a segmentation (B, H, W[, 1]) and per-env ids (B, L)."""
    seg = segmentation[..., 0] if segmentation.dim() == 4 else segmentation
    seg = seg.long()
    return (seg[..., None] == ids[:, None, None, :].to(seg.device)).any(-1)


def set_robot_visible(env, visible: bool) -> None:
    """Show / hide the robot's visuals (CPU render only: visibility of its render bodies)."""
    if env.gpu_sim_enabled:
        raise RuntimeError("set_robot_visible works with the CPU simulation backend only")
    for link in env.agent.robot.links:
        for obj in link._objs:
            body = obj.entity.find_component_by_type(sapien.render.RenderBodyComponent)
            if body is not None:
                body.visibility = 1.0 if visible else 0.0


def render_camera(env, camera: str = "base_camera", pose: sapien.Pose | None = None, links: Iterable[str] | None = None) -> dict[str, torch.Tensor]:
    """Render one of the env's cameras now (optionally moved to ``pose`` first and moved back
    after): ``rgb`` (B, H, W, 3) uint8, ``depth`` (B, H, W) float metres, ``segmentation``
    (B, H, W) long, ``mask`` (B, H, W) bool (object links), ``K`` (B, 3, 3), ``E`` (B, 3, 4)."""
    from tac_maniskill.keypoints.geometry import depth_to_metres

    sensor = env._sensors.get(camera) if hasattr(env, "_sensors") else None
    if sensor is None:
        raise ValueError(f"env has no camera {camera!r} (cameras: {list(getattr(env, '_sensors', {}))})")
    old = None
    if pose is not None:
        old = sensor.camera.get_local_pose()
        sensor.camera.set_local_pose(pose)
    try:
        env.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        sensor.capture()
        images = sensor.get_obs(rgb=True, depth=True, position=False, segmentation=True)
        params = sensor.get_params()
    finally:
        if old is not None:
            sensor.camera.set_local_pose(old.sp)
    seg = images["segmentation"][..., 0].long()
    return {
        "rgb": images["rgb"][..., :3],
        "depth": depth_to_metres(images["depth"]),
        "segmentation": seg,
        "mask": object_mask(seg, object_link_ids(env, links)),
        "K": params["intrinsic_cv"].float(),
        "E": params["extrinsic_cv"].float(),
    }


# ---------------------------------------------------------------------------------- sampling
def _look_at(eye: np.ndarray, target: np.ndarray) -> sapien.Pose:
    from mani_skill.utils import sapien_utils

    return sapien_utils.look_at(eye=eye.tolist(), target=target.tolist()).sp


def sample_view_poses(rng: np.random.Generator, fam: FamilySpec, focus: np.ndarray, base_distance: float, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random (eye, target) pairs around ``focus`` (3,) for the family's view ranges."""
    out = []
    while len(out) < n:
        az = math.radians(rng.uniform(*fam.azimuth_range))
        el = math.radians(rng.uniform(*fam.elevation_range))
        r = base_distance * rng.uniform(*fam.distance_scale)
        target = focus + rng.uniform(-fam.target_jitter, fam.target_jitter, 3)
        eye = target + r * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        if eye[2] < 0.04:
            continue
        out.append((eye, target))
    return out


# ---------------------------------------------------------------------------------- capture
def capture_scene(env, fam: FamilySpec, rng: np.random.Generator, n_views: int, robot_visible: bool) -> dict[str, np.ndarray]:
    """Render ``n_views`` views (view 0: the policy camera) of the env's current scene (env 0)."""
    u = env.unwrapped
    kp = u.semantic_keypoints()[0].cpu().numpy()
    names = list(u.keypoint_names)
    focus_idx = [names.index(n) for n in fam.focus_keypoints] if fam.focus_keypoints else list(range(len(names)))
    focus = kp[focus_idx].mean(0)
    base_eye = np.asarray(type(u).CAMERA_EYE, dtype=np.float64)
    poses = [None] + [_look_at(e, t) for e, t in sample_view_poses(rng, fam, focus, float(np.linalg.norm(base_eye - focus)), n_views - 1)]
    set_robot_visible(u, robot_visible)
    views = []
    try:
        for pose in poses:
            views.append(render_camera(u, pose=pose, links=fam.mask_links))
    finally:
        set_robot_visible(u, True)
    cat = {k: torch.cat([v[k] for v in views]).cpu().numpy() for k in views[0]}
    link_ids = {name: int(link.per_scene_id.reshape(-1)[0]) for name, link in u._object_links.items()}
    return {
        "rgb": cat["rgb"].astype(np.uint8),
        "depth": np.clip(np.round(cat["depth"] * 1000.0), 0, 65535).astype(np.uint16),
        "mask": cat["mask"].astype(bool),
        "segmentation": cat["segmentation"].astype(np.int16),
        "K": cat["K"].astype(np.float32),
        "E": cat["E"].astype(np.float32),
        "keypoints": kp.astype(np.float32),
        "keypoint_names": np.array(names),
        "object_axes": u.object_axes()[0].cpu().numpy().astype(np.float32),
        "link_names": np.array(list(link_ids)),
        "link_ids": np.array(list(link_ids.values()), dtype=np.int16),
        "robot_visible": np.array(robot_visible),
    }


def capture_family(
    family: str,
    out_dir: Path,
    n_objects: int = 10,
    poses_per_object: int = 4,
    views_per_pose: int = 12,
    robot_visible_fraction: float = 0.5,
    seed: int = 0,
    progress: bool = True,
    env_kwargs: dict | None = None,
) -> dict[str, Any]:
    """Capture ``n_objects`` training variations (indices 0..n-1 of the train split) x
    ``poses_per_object`` resets x ``views_per_pose`` views into ``out_dir``; returns the meta.
    ``env_kwargs`` replace the family's (``FamilySpec.env_kwargs``), e.g. another variation
    group (``{"handle_family": "varied"}``); the meta records the ones used."""
    import gymnasium as gym
    from tqdm import tqdm

    import tac_maniskill  # noqa: F401  (registers the tasks)

    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; allowed {sorted(FAMILIES)}")
    fam = FAMILIES[family]
    if env_kwargs is not None:
        fam = replace(fam, env_kwargs=dict(env_kwargs))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([seed, list(FAMILIES).index(family)])
    scenes = []
    bar = tqdm(total=n_objects * poses_per_object * views_per_pose, desc=f"capture {family}", unit="view", disable=not progress)
    k = 0
    for obj in range(n_objects):
        env = gym.make(fam.env_id, obs_mode="state", split="train", variation=obj, **fam.env_kwargs)
        try:
            for p in range(poses_per_object):
                reset_seed = int(rng.integers(2**31 - 1))
                env.reset(seed=reset_seed)
                robot_visible = bool(rng.random() < robot_visible_fraction)
                data = capture_scene(env, fam, rng, views_per_pose, robot_visible)
                path = out_dir / f"scene_{k:04d}.npz"
                np.savez_compressed(path, **data)
                scenes.append({"file": path.name, "variation": obj, "reset_seed": reset_seed, "robot_visible": robot_visible,
                               "views": views_per_pose, "object_pixels_view0": int(data["mask"][0].sum())})
                k += 1
                bar.update(views_per_pose)
        finally:
            env.close()
    bar.close()
    meta = {
        "family": family,
        "family_spec": asdict(fam),
        "split": "train",
        "n_objects": n_objects,
        "poses_per_object": poses_per_object,
        "views_per_pose": views_per_pose,
        "robot_visible_fraction": robot_visible_fraction,
        "seed": seed,
        "scenes": scenes,
        "format": "see tac_maniskill.keypoints.capture",
    }
    (out_dir / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta


def group_env_kwargs(family: str, handle_family: str | None = None, variation_group: str | None = None) -> dict | None:
    """The env kwargs that make the family's task env use another variation group: the door's
    ``handle_family``, the button's and block's ``variation_group`` (None when neither is given:
    the family's own, ``FamilySpec.env_kwargs``); ValueError naming the allowed groups."""
    from tac_maniskill.assets.variations import TASK_GROUPS

    task = FAMILIES[family].task
    if handle_family is not None and variation_group is not None:
        raise ValueError("--handle-family (door) and --variation-group (button, block): give one")
    if handle_family is not None:
        if family != "door":
            raise ValueError(f"--handle-family is for the door, not the {family} family: use --variation-group")
        if handle_family not in TASK_GROUPS[task]:
            raise ValueError(f"--handle-family {handle_family!r}: allowed {list(TASK_GROUPS[task])}")
        return {"handle_family": handle_family}
    if variation_group is not None:
        if family == "door":
            raise ValueError("--variation-group is for the button and the block: the door takes --handle-family")
        if variation_group not in TASK_GROUPS[task]:
            raise ValueError(f"--variation-group {variation_group!r}: allowed {list(TASK_GROUPS[task])}")
        return {"variation_group": variation_group}
    return None


def list_scenes(data_dir: Path) -> list[Path]:
    paths = sorted(Path(data_dir).glob("scene_*.npz"))
    if not paths:
        raise FileNotFoundError(f"no captured scenes (scene_*.npz) in {data_dir}; run baselines/capture_views.py first")
    return paths


def load_scene(path: Path) -> dict[str, np.ndarray]:
    """One captured scene; ``depth`` comes back as float32 metres."""
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["depth"] = d["depth"].astype(np.float32) / 1000.0
    return d
